"""The detach motion of the lift segment: a straight pull, or a pull that bends and twists the fruit.

Skilled pickers do not pull a strawberry straight off: they bend it over against its stalk and twist it,
which lowers the force needed to break the stalk at the calyx (Dimeas et al., "Towards designing a robot
gripper for efficient strawberry harvesting", RAAD 2013; the world's junction criterion,
:mod:`uncle_exec.world.abscission`, is why a bend helps there too). ``bend_twist`` does that while
pulling: over the first ``rotate_fraction`` of the lift the TCP, which sits at the grasp centre, turns

* by ``bend`` about the grasp's approach axis a (through the grasp centre: the fruit's hanging axis,
  and its stalk, tilt sideways in the plane ⟂ a; the jaws hold that rotation with the lateral
  friction of two pads a fruit radius apart, much more than their torsional friction would hold
  about the jaw axis), and
* by ``twist`` about the world vertical through the grasp centre (the stalk's axis of a hanging fruit),

while its position follows the same pull line as the straight pull (back along −a by ``lift_back``, up
by ``lift_up``); then the rotation is held and the retreat goes straight back along −a. The sign of the
rotation is free (a mirror image); the planner tries +1, then −1, and, with ``fallback_pull``, the
straight pull when neither fits.

Frames: poses (4, 4) in the robot base frame; ``up`` is world +z expressed in that frame. Angles in rad.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field
from scipy.spatial.transform import Rotation

from ..config import StrictModel
from .cartesian import MAX_JUMP
from .ik import dls


class DetachSettings(StrictModel):
    """The lift segment's detach motion (angles in rad; see the module docstring).

    Attributes:
        motion: ``pull`` (straight, the rotation of the grasp kept) or ``bend_twist``.
        bend: rotation about the grasp's approach axis (tilts the stalk sideways) [rad].
        twist: rotation about the world vertical through the grasp centre [rad].
        rotate_fraction: the rotation is complete after this fraction of the pull.
        rotation_step: largest rotation between two IK waypoints of the lift [rad].
        fallback_pull: plan the straight pull when neither sign of the rotation fits.
    """

    motion: Literal["pull", "bend_twist"] = "pull"
    # Angles: a picker's bend of the fruit over against its stalk is a fraction of a right angle; 0.5 rad (29 deg)
    # stays inside the jaw-verticality limit the planner keeps for grasps (|jaw . z| <= 0.5 -> 30 deg) and inside the
    # Z1's wrist range for every grasp the harvest plans. The twist is a quarter turn's half (0.6 rad, 34 deg).
    # Neither angle is measured: the pick-curve benchmark sweeps them.
    bend: float = Field(0.5, ge=0.0, le=1.2)
    twist: float = Field(0.6, ge=0.0, le=1.6)
    rotate_fraction: float = Field(0.5, gt=0.0, le=1.0)
    rotation_step: float = Field(0.05, gt=0.0, le=0.3)
    fallback_pull: bool = True

    def signs(self) -> list[float]:
        """Rotation signs to try in order (0 = the straight pull)."""
        if self.motion == "pull" or (self.bend == 0.0 and self.twist == 0.0):
            return [0.0]
        return [1.0, -1.0] + ([0.0] if self.fallback_pull else [])


def detach_rotation(T_grasp: np.ndarray, up: np.ndarray, settings: DetachSettings, sign: float, s: float) -> np.ndarray:
    """(3, 3) TCP rotation at fraction ``s`` ∈ [0, 1] of the lift for a grasp ``T_grasp`` (4, 4)."""
    g = min(1.0, max(0.0, s) / settings.rotate_fraction) * sign
    a = T_grasp[:3, 2] / np.linalg.norm(T_grasp[:3, 2])
    z = np.asarray(up, dtype=float) / np.linalg.norm(up)
    R = Rotation.from_rotvec(g * settings.twist * z) * Rotation.from_rotvec(g * settings.bend * a)
    return R.as_matrix() @ T_grasp[:3, :3]


def lift_waypoints(T_grasp: np.ndarray, T_lift: np.ndarray, up: np.ndarray, settings: DetachSettings, sign: float,
                   step: float) -> list[np.ndarray]:
    """TCP poses (4, 4) from the grasp to the end of the lift: positions on the straight line to ``T_lift``'s,
    rotations per :func:`detach_rotation`; spaced ≤ ``step`` [m] and ≤ ``settings.rotation_step``."""
    p0, p1 = T_grasp[:3, 3], T_lift[:3, 3]
    total = abs(sign) * float(np.hypot(settings.bend, settings.twist))
    n = max(1, int(np.ceil(np.linalg.norm(p1 - p0) / step)),
            int(np.ceil(total / settings.rotate_fraction / settings.rotation_step)))
    out = []
    for k in range(n + 1):
        s = k / n
        T = np.eye(4)
        T[:3, :3] = detach_rotation(T_grasp, up, settings, sign, s)
        T[:3, 3] = p0 + (p1 - p0) * s
        out.append(T)
    return out


def end_pose(T_grasp: np.ndarray, T_lift: np.ndarray, up: np.ndarray, settings: DetachSettings, sign: float) -> np.ndarray:
    """The lift's last pose: ``T_lift``'s position with the full detach rotation."""
    T = np.asarray(T_lift, dtype=float).copy()
    T[:3, :3] = detach_rotation(T_grasp, up, settings, sign, 1.0)
    return T


def waypoint_path(robot, q0: np.ndarray, poses: list[np.ndarray]) -> tuple[np.ndarray | None, str]:
    """Joint waypoints (n, 6) following ``poses`` (the first is ``q0``'s TCP pose): IK at each from the previous
    solution (extrapolated), refusing a joint jump above ``MAX_JUMP``. (None, reason) when one fails."""
    qs = [np.asarray(q0, dtype=float)]
    for k, T in enumerate(poses[1:], start=1):
        guess = qs[-1] if len(qs) < 2 else 2.0 * qs[-1] - qs[-2]
        q, ep, er, ok = dls(robot, T, guess, max_iterations=50)
        if not ok:
            q, ep, er, ok = dls(robot, T, qs[-1], max_iterations=100)
        if not ok:
            return None, f"no IK at {k}/{len(poses) - 1} of the detach motion ({ep * 1000:.1f} mm, {er:.3f} rad off)"
        jump = float(np.abs(q - qs[-1]).max())
        if jump > MAX_JUMP:
            return None, f"the arm would jump {jump:.2f} rad at {k}/{len(poses) - 1} of the detach motion"
        qs.append(q)
    return np.array(qs), ""


def open_side(T_world_grasp: np.ndarray, centres: np.ndarray, reach: float = 0.08) -> float:
    """The side of the cluster with more room, along the grasp's jaw axis x: +1 or −1 when the nearest
    neighbour centre (``centres`` (N, 3), world [m]) within ``reach`` [m] of the grasp centre lies farther
    on that side (a side without one is open), 0 when no neighbour is within reach."""
    c = np.asarray(centres, dtype=float).reshape(-1, 3)
    if not len(c):
        return 0.0
    T = np.asarray(T_world_grasp, dtype=float)
    d = c - T[:3, 3]
    dist, s = np.linalg.norm(d, axis=1), d @ T[:3, 0]
    near = dist < reach
    if not near.any():
        return 0.0
    pos = dist[near & (s > 0.0)].min(initial=np.inf)
    neg = dist[near & (s <= 0.0)].min(initial=np.inf)
    return 1.0 if pos > neg else -1.0


def neighbour_centres(obstacles: list, target_fruit_id: int | None) -> np.ndarray:
    """(N, 3) world centres [m] of the neighbouring fruit models (kind ``fruit``, not the target): the mean of a
    hull's vertices, else the shape's pose."""
    out = []
    for s in obstacles:
        if s.kind != "fruit" or s.fruit_id == target_fruit_id:
            continue
        local = np.zeros(3) if s.vertices is None or not len(s.vertices) else np.asarray(s.vertices).mean(axis=0)
        out.append(s.pose[:3, :3] @ local + s.pose[:3, 3])
    return np.array(out).reshape(-1, 3)
