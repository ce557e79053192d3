"""The transfer of a picked fruit to the basket: the place path, planned around the neighbours too.

After the retreat the arm carries the fruit from in front of the plant to the basket drop pose. Planned
around the static parts alone, that joint path may sweep the arm through the fruit still hanging next to
the one just picked (measured: a finger hitting a truss-mate in the ``place`` phase). So the place is
planned with the profile's neighbour models of the pick (the fruit it perceived before the pick, minus
the target) and the static parts and stems as they are now; only when no such path exists (a neighbour
model the retreat ended next to, e.g. after a planned push) is it planned around the static parts alone,
as before. A profile that does not model fruit (``naive``) plans around the static parts either way.
Both executors use it: the simulated harvest (:func:`plan_transfer`) and the real arm
(:mod:`uncle_exec.real.harvest`, with the scenario's static scene and the measured joints). World frame, m.
"""

from __future__ import annotations

import numpy as np


def plan_transfer(world, profile, pick_scene, attached_radius: float):
    """Place path (a ``PathSegment`` named ``place``) from the simulated arm's configuration now to the basket
    drop pose: :func:`plan_transfer_from` with the world's arm, static parts and stems now and drop pose.

    Args:
        world: the built world (the arm's state now, its static parts and stems now, the drop pose).
        profile: the planner profile (it decides whether fruit are modelled at all).
        pick_scene: the pick's :class:`~uncle_exec.planning.PlanningScene` (its neighbour fruit models).
        attached_radius: radius [m] of the fruit held at the TCP.
    """
    return plan_transfer_from(world.robot, world.T_world_base, list(world.static_obstacle_specs()),
                              np.asarray(world.arm.get_q(), dtype=float), world.basket_drop_pose(), profile,
                              pick_scene.obstacles, attached_radius)


def plan_transfer_from(robot, T_world_base: np.ndarray, static: list, q: np.ndarray, T_world_drop: np.ndarray,
                       profile, pick_obstacles: list, attached_radius: float):
    """Place path from ``q`` to ``T_world_drop`` around the pick's neighbour models and ``static``, or around
    ``static`` alone when no such path exists; the one implementation of both executors (the real arm calls it
    with the scenario's static scene and its measured joints).

    Args:
        robot: the :class:`~uncle_exec.robot.RobotModel`.
        T_world_base: robot base pose (4, 4) in the world.
        static: obstacle specs that are not fruit (static parts, stems), world frame.
        q: the arm's joints [rad] (6,) the place starts from.
        T_world_drop: TCP drop pose (4, 4) above the basket.
        profile: the planner profile (a profile that does not model fruit plans around ``static`` alone).
        pick_obstacles: the pick scene's obstacle specs; its ``kind == "fruit"`` ones (the neighbour models,
            the target is not among them) are planned around.
        attached_radius: radius [m] of the fruit held at the TCP.

    Returns:
        (the ``PathSegment`` or the static-only plan's ``PlanFailure``, ``{"around": "neighbours" | "static",
        "neighbours": n}``, with ``"neighbours_failed"``: why, when the neighbours-aware plan failed); ``n`` is
        the number of neighbour models planned around (0 when around the static parts).
    """
    from ..planning import PlanFailure, PlanningScene, plan_place

    q = np.asarray(q, dtype=float)
    fruit = [s for s in pick_obstacles if s.kind == "fruit"] if profile.models_kind("fruit") else []
    info: dict = {}
    if fruit:
        place = plan_place(PlanningScene(robot, T_world_base, static + fruit, q), q, T_world_drop, profile,
                           attached_radius=attached_radius)
        if not isinstance(place, PlanFailure):
            return place, {"around": "neighbours", "neighbours": len(fruit)}
        info["neighbours_failed"] = str(place)
    place = plan_place(PlanningScene(robot, T_world_base, static, q), q, T_world_drop, profile,
                       attached_radius=attached_radius)
    return place, {"around": "static", "neighbours": 0, **info}
