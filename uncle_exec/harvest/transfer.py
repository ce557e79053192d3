"""The transfer of a picked fruit to the basket: the place path, planned around the neighbours too.

After the retreat the arm carries the fruit from in front of the plant to the basket drop pose. Planned
around the static parts alone, that joint path may sweep the arm through the fruit still hanging next to
the one just picked (measured: a finger hitting a truss-mate in the ``place`` phase). So the place is
planned with the profile's neighbour models of the pick (the fruit it perceived before the pick, minus
the target) and the static parts and stems as they are now; only when no such path exists (a neighbour
model the retreat ended next to, e.g. after a planned push) is it planned around the static parts alone,
as before. A profile that does not model fruit (``naive``) plans around the static parts either way.
World frame, m.
"""

from __future__ import annotations

import numpy as np


def plan_transfer(world, profile, pick_scene, attached_radius: float):
    """Place path (a ``PathSegment`` named ``place``) from the arm's configuration now to the basket drop pose,
    or the ``PlanFailure`` of the static-only fallback; with ``"around"``: ``"neighbours"`` or ``"static"``
    (what the returned path was planned around) and, when the neighbours-aware plan failed, why.

    Args:
        world: the built world (the arm's state now, its static parts and stems now, the drop pose).
        profile: the planner profile (it decides whether fruit are modelled at all).
        pick_scene: the pick's :class:`~uncle_exec.planning.PlanningScene` (its neighbour fruit models).
        attached_radius: radius [m] of the fruit held at the TCP.
    """
    from ..planning import PlanFailure, PlanningScene, plan_place

    robot, q = world.robot, np.asarray(world.arm.get_q(), dtype=float)
    static = list(world.static_obstacle_specs())
    fruit = [s for s in pick_scene.obstacles if s.kind == "fruit"] if profile.models_kind("fruit") else []
    info: dict = {}
    if fruit:
        place = plan_place(PlanningScene(robot, world.T_world_base, static + fruit, q), q, world.basket_drop_pose(),
                           profile, attached_radius=attached_radius)
        if not isinstance(place, PlanFailure):
            return place, {"around": "neighbours"}
        info["neighbours_failed"] = str(place)
    place = plan_place(PlanningScene(robot, world.T_world_base, static, q), q, world.basket_drop_pose(), profile,
                       attached_radius=attached_radius)
    return place, {"around": "static", **info}
