"""Planning scenes and pick queries from a built :class:`~uncle_exec.world.scene.World`.

Used by ``uncle-exec plan``, ``uncle-exec bench plan`` and the tests; the harvest loop builds its own
scene from perceived clouds. World frame throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import ObstacleSpec
from .obstacles import fruit_obstacles_from_cloud
from .pick import PlanningScene
from .profile import PlannerProfile


@dataclass(frozen=True)
class CentroidGrasp:
    """A grasp at a fruit centroid: ``pose`` (4, 4) world TCP pose (x closing, z approach), ``width`` [m]."""

    pose: np.ndarray
    width: float
    score: float = 1.0


def centroid_grasp(centre_world: np.ndarray, T_world_base: np.ndarray, width: float = 0.05,
                   pitch: float = 0.0) -> CentroidGrasp:
    """The paper's simplified centroid grasp: approach horizontal from the robot base toward the fruit
    centroid (tilted down by ``pitch`` rad), jaw-closing axis horizontal."""
    c = np.asarray(centre_world, dtype=float)
    d = c - np.asarray(T_world_base)[:3, 3]
    d[2] = 0.0
    d = d / max(np.linalg.norm(d), 1e-9)
    z = np.cos(pitch) * d + np.array([0.0, 0.0, -np.sin(pitch)])
    x = np.cross([0.0, 0.0, 1.0], d)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = c
    return CentroidGrasp(T, float(width))


def fruit_centre(world, fid: int) -> np.ndarray:
    """(3,) solid centroid of fruit ``fid`` in the world frame (current pose)."""
    T = world.fruit_pose(fid)
    return T[:3, :3] @ world.fruits[fid].shape.centroid() + T[:3, 3]


def world_obstacles(world, profile: PlannerProfile, rng: np.random.Generator, clouds: dict[int, np.ndarray] | None = None,
                    n_points: int = 400) -> list[ObstacleSpec]:
    """Static specs of the world plus one obstacle per fruit from its cloud.

    ``clouds`` (fruit id → (N, 3) world points) stands for the perceived / completed clouds; missing
    fruit use ``n_points`` ground-truth surface points (a perfect completion).
    """
    specs = list(world.static_obstacle_specs())
    for f in world.fruits:
        pts = clouds.get(f.fruit_id) if clouds else None
        if pts is None:
            pts = world.gt_surface_points(f.fruit_id, n_points, rng)
        specs.append(fruit_obstacles_from_cloud(pts, f.fruit_id, profile.obstacle_representation, profile.clearance))
    return specs


def scene_from_world(world, profile: PlannerProfile, rng: np.random.Generator, q_start: np.ndarray | None = None,
                     clouds: dict[int, np.ndarray] | None = None) -> PlanningScene:
    """A :class:`PlanningScene` for ``world`` with the arm at ``q_start`` (default: its current configuration)."""
    q = world.arm.get_q() if q_start is None else np.asarray(q_start, dtype=float)
    return PlanningScene(world.robot, world.T_world_base.copy(), world_obstacles(world, profile, rng, clouds), q)


def body_labels(world, kinds: tuple[str, ...]) -> dict[str, int]:
    """PyBullet bodies of the world whose class is in ``kinds`` (label → body id), for the re-check.

    Static bodies keep their names; fruit are labelled ``fruit_<id>``.
    """
    out: dict[str, int] = {}
    spec_kind = {s.name: s.kind for s in world.static_obstacle_specs()}
    for sb in world.static_bodies:
        if spec_kind.get(sb.name, "static") in kinds:
            out[sb.name] = sb.body_id
    if "fruit" in kinds:
        for f in world.fruits:
            out[f"fruit_{f.fruit_id}"] = f.body_id
    return out
