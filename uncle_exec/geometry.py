"""Small shared geometry types and pose helpers (no stage-specific logic).

Poses are 4x4 homogeneous matrices ``T_a_b`` mapping points in frame b to frame a
(``p_a = T_a_b @ [p_b, 1]``). Units: metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

ObstacleKind = Literal["static", "stem", "fruit", "leaf"]
ShapeKind = Literal["box", "sphere", "cylinder", "capsule", "ellipsoid", "hull"]


def make_pose(position=(0.0, 0.0, 0.0), quat_xyzw=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    """4x4 pose from a position (3,) [m] and a quaternion (x, y, z, w)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(np.asarray(quat_xyzw, dtype=float)).as_matrix()
    T[:3, 3] = np.asarray(position, dtype=float)
    return T


def pose_to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a 4x4 pose into position (3,) and quaternion (x, y, z, w) (4,)."""
    T = np.asarray(T, dtype=float)
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 pose."""
    R, p = T[:3, :3], T[:3, 3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ p
    return Ti


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply pose ``T`` (4,4) to ``points`` (N,3); returns (N,3)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    return pts @ T[:3, :3].T + T[:3, 3]


@dataclass
class ObstacleSpec:
    """One collision object of the scene, as the planner sees it (world frame).

    Attributes:
        name: unique, human-readable (``"gutter"``, ``"stem_3"``, ``"fruit_2"``).
        kind: obstacle class, used by planner profiles to decide what is modelled.
        shape: primitive type.
        size: shape parameters [m]: box -> half extents (3,); sphere -> (radius,);
            cylinder/capsule -> (radius, length) along the local z axis; ellipsoid -> semi-axes (3,);
            hull -> (rounding radius,) optional: the hull grown by this offset (0 / empty = sharp; see ``vertices``).
        pose: (4,4) world pose of the shape's centre / local frame.
        vertices: (V,3) hull vertices in the local frame (``shape == "hull"`` only).
        fruit_id: the fruit this obstacle stands for (``kind == "fruit"``), else None.
    """

    name: str
    kind: ObstacleKind
    shape: ShapeKind
    size: np.ndarray
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))
    vertices: np.ndarray | None = None
    fruit_id: int | None = None
