"""Straight TCP lines as joint polylines (approach, lift, retreat), robot base frame.

The line a → b (positions interpolated, the rotation of b kept) is followed by a joint polyline whose
TCP never leaves the line by more than ``tolerance`` (checked at 8 interior samples per edge with the
batched forward kinematics): IK at the end, then IK at the midpoint of any edge that strays, recursively.
When that fails (no convergence, a jump), IK waypoints every ``step`` along the line are used instead.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from ..robot import RobotModel
from .ik import dls
from .kinematics import BatchKinematics

MAX_JUMP = 0.25  # rad: largest joint change allowed between consecutive waypoints


@cache
def _kin(robot: RobotModel) -> tuple[BatchKinematics, np.ndarray]:
    tcp = np.array(robot.pin_model.frames[robot.tcp_frame_id].placement.homogeneous)
    return BatchKinematics(robot), tcp


def _deviation(robot: RobotModel, qa, qb, pa, pb, Rb) -> tuple[float, float]:
    """Largest TCP distance from the segment pa–pb [m] and rotation error to Rb [rad] along qa → qb."""
    kin, tcp = _kin(robot)
    t = np.linspace(0.0, 1.0, 10)[1:-1, None]
    T = kin.joint_frames(qa + (qb - qa) * t)[:, 6] @ tcp
    p = T[:, :3, 3]
    u = pb - pa
    s = np.clip(((p - pa) @ u) / max(float(u @ u), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(p - (pa + s[:, None] * u), axis=1).max()
    cosang = (np.einsum("nij,ij->n", T[:, :3, :3], Rb) - 1.0) / 2.0
    return float(dist), float(np.arccos(np.clip(cosang, -1.0, 1.0)).max())


def cartesian_line(robot: RobotModel, q0: np.ndarray, T_base_a: np.ndarray, T_base_b: np.ndarray, step: float,
                   tolerance: float = 1e-3, rot_tolerance: float = 0.01) -> tuple[np.ndarray | None, str]:
    """Joint waypoints (n, 6) from ``q0`` (TCP at ``T_base_a``) along the straight TCP line to ``T_base_b``.

    Returns (None, reason) when the line leaves the reachable set or would need a jump.
    """
    path = _adaptive(robot, np.asarray(q0, dtype=float), T_base_a, T_base_b, tolerance, rot_tolerance)
    if path is not None:
        return path, ""
    return _stepped(robot, np.asarray(q0, dtype=float), T_base_a, T_base_b, step)


def _adaptive(robot, q0, Ta, Tb, tol, rot_tol, max_depth: int = 6) -> np.ndarray | None:
    pa, pb, Rb = Ta[:3, 3], Tb[:3, 3], Tb[:3, :3]
    qb, _, _, ok = dls(robot, Tb, q0, max_iterations=50)
    if not ok or np.abs(qb - q0).max() > 4 * MAX_JUMP:
        return None

    def refine(qa, qb, ta, tb, depth):
        p0, p1 = pa + (pb - pa) * ta, pa + (pb - pa) * tb
        dist, rot = _deviation(robot, qa, qb, p0, p1, Rb)
        if dist <= tol and rot <= rot_tol and np.abs(qb - qa).max() <= MAX_JUMP:
            return [qb]
        if depth >= max_depth:
            return None
        tm = (ta + tb) / 2.0
        Tm = Tb.copy()
        Tm[:3, 3] = pa + (pb - pa) * tm
        qm, _, _, ok = dls(robot, Tm, (qa + qb) / 2.0, max_iterations=50)
        if not ok:
            return None
        left = refine(qa, qm, ta, tm, depth + 1)
        right = refine(qm, qb, tm, tb, depth + 1) if left is not None else None
        return None if right is None else left + right

    rest = refine(q0, qb, 0.0, 1.0, 0)
    return None if rest is None else np.array([q0] + rest)


def _stepped(robot, q0, Ta, Tb, step) -> tuple[np.ndarray | None, str]:
    pa, pb = Ta[:3, 3], Tb[:3, 3]
    n = max(1, int(np.ceil(np.linalg.norm(pb - pa) / step)))
    qs = [q0]
    for k in range(1, n + 1):
        T = Tb.copy()
        T[:3, 3] = pa + (pb - pa) * k / n
        guess = qs[-1] if len(qs) < 2 else 2.0 * qs[-1] - qs[-2]  # extrapolate along the line
        q, ep, _, ok = dls(robot, T, guess, max_iterations=50)
        if not ok:
            return None, f"no IK at {k}/{n} of the line ({ep * 1000:.1f} mm off)"
        if np.abs(q - qs[-1]).max() > MAX_JUMP:
            return None, f"the arm would jump {np.abs(q - qs[-1]).max():.2f} rad at {k}/{n} of the line"
        qs.append(q)
    return np.array(qs), ""
