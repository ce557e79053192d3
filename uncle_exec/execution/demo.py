"""Ground-truth picks for benchmarks and end-to-end checks of the execution stage.

A *centroid grasp* closes the jaws horizontally (x along world y) on a fruit's true centroid,
approaching along +x tilted ``pitch`` rad downwards (world frame); the planner then plans it with
every fruit modelled as its bounding sphere. Perception and grasp decisions are not involved: this
isolates planning → trajectory → execution.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..geometry import ObstacleSpec, make_pose, transform_points

log = logging.getLogger(__name__)


@dataclass
class CentroidGrasp:
    """A grasp in the ``Grasp`` convention: ``pose`` (4,4) world TCP pose (x closing, z approach),
    ``width`` [m]."""

    pose: np.ndarray
    width: float


def fruit_centroid(world, fid: int) -> np.ndarray:
    """(3,) world position of fruit ``fid``'s solid centroid now."""
    f = world.fruits[fid]
    return transform_points(world.fruit_pose(fid), f.shape.centroid()[None])[0]


def fruit_specs(world) -> list[ObstacleSpec]:
    """Every fruit as its bounding sphere about the centroid (world frame)."""
    return [
        ObstacleSpec(f"fruit_{f.fruit_id}", "fruit", "sphere", np.array([f.shape.bounding_radius()]),
                     make_pose(fruit_centroid(world, f.fruit_id)), fruit_id=f.fruit_id)
        for f in world.fruits
    ]


def centroid_grasp(world, fid: int, pitch: float = 0.3) -> CentroidGrasp:
    """Horizontal jaws on the centroid, approach along +x tilted ``pitch`` [rad] down."""
    z = np.array([np.cos(pitch), 0.0, -np.sin(pitch)])
    x = np.array([0.0, 1.0, 0.0])
    G = np.eye(4)
    G[:3, 0], G[:3, 1], G[:3, 2], G[:3, 3] = x, np.cross(z, x), z, fruit_centroid(world, fid)
    return CentroidGrasp(G, 2.0 * float(world.fruits[fid].shape.max_radius))


def plan_centroid_pick(world, fid: int, pitches=(0.3, 0.6, 0.9), profile: str = "fruit_aware"):
    """The first pitch for which the planner finds a pick of fruit ``fid`` from the arm's current pose.

    Returns ``(plan, grasp)`` or ``(failure, None)`` with the last :class:`PlanFailure`.
    """
    from ..planning.pick import PickPlan, PlanningScene, plan_pick

    scene = PlanningScene(world.robot, world.T_world_base, world.static_obstacle_specs() + fruit_specs(world),
                          world.arm.get_q())
    last = None
    for pitch in pitches:
        grasp = centroid_grasp(world, fid, pitch)
        plan = plan_pick(scene, fid, grasp, profile)
        if isinstance(plan, PickPlan):
            return plan, grasp
        last = plan
        log.debug("fruit %d pitch %.2f: %s", fid, pitch, plan)
    return last, None
