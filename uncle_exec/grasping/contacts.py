"""Contact estimation and contact wrenches (friction cones) for parallel-jaw grasps.

Contacts: each jaw starts at the open position and steps along the closing axis towards the jaw centre; the
first cloud point within the pad radius of the closing line stops it. Stepping continuously, that is the
point of the closing tube with the smallest (left jaw) / largest (right jaw) coordinate along x.

Wrenches: a contact with inward unit normal n (the direction the jaw pushes) and tangents t1, t2 has the
friction-cone edges f_j = n + μ (cos θ_j t1 + sin θ_j t2), θ_j = 2π j / N_dir, and wrenches
w_j = [f_j ; (c − o) × f_j / ρ] with o the cloud centroid and ρ the torque scale [m] (dimensionless result).
The soft-finger model adds a torsional moment ± γ n / ρ to each edge (γ [m] = torsional friction per unit
normal force), which gives a single two-contact grasp force closure; hard contacts never do.
"""

from __future__ import annotations

import numpy as np

from .types import GraspSet


def closing_local(grasps: GraspSet, points: np.ndarray) -> np.ndarray:
    """Points in each grasp frame: (G, N, 3) local coordinates (x closing, y, z approach) [m], float32."""
    p = np.asarray(points, dtype=np.float32)
    c = grasps.centers.astype(np.float32)
    r = grasps.poses[:, :3, :3].astype(np.float32)  # columns: axes
    rel = [p[None, :, j] - c[:, j, None] for j in range(3)]  # 3 x (G, N)
    return np.stack(
        [rel[0] * r[:, 0, k, None] + rel[1] * r[:, 1, k, None] + rel[2] * r[:, 2, k, None] for k in range(3)], axis=2
    )


def find_contacts(
    grasps: GraspSet, points: np.ndarray, contact_radius: float, local: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Contacts of the closing jaws on ``points`` (N, 3).

    Returns:
        contacts (G, 2, 3) world (left = −x jaw, right = +x jaw), ok (G,) bool: False when no cloud point lies
        in the closing tube (the jaws close on nothing); then contacts hold the jaw centre.
    """
    idx, ok = contact_indices(grasps, points, contact_radius, local)
    contacts = np.where(ok[:, None, None], points[np.maximum(idx, 0)], grasps.centers[:, None, :])
    return contacts, ok


def contact_indices(
    grasps: GraspSet, points: np.ndarray, contact_radius: float, local: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Point indices (G, 2) of the left/right contacts (−1 when none) and ok (G,)."""
    g = len(grasps)
    if g == 0:
        return np.zeros((0, 2), dtype=int), np.zeros(0, dtype=bool)
    q = closing_local(grasps, points) if local is None else local
    in_tube = q[:, :, 1] ** 2 + q[:, :, 2] ** 2 <= contact_radius**2
    ok = in_tube.any(axis=1)
    xs = q[:, :, 0]
    left = np.argmin(np.where(in_tube, xs, np.inf), axis=1)
    right = np.argmax(np.where(in_tube, xs, -np.inf), axis=1)
    idx = np.stack([left, right], axis=1)
    idx[~ok] = -1
    return idx, ok


def _tangents(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(n[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def contact_wrenches(
    contacts: np.ndarray,
    inward_normals: np.ndarray,
    centroid: np.ndarray,
    mu: float,
    n_dir: int,
    torque_scale: float,
    model: str = "hard",
    torsion: float = 0.0,
) -> np.ndarray:
    """Friction-cone wrenches of C contacts.

    Args:
        contacts: (C, 3) contact points [m].
        inward_normals: (C, 3) unit force directions into the object.
        centroid: (3,) torque reference point [m].
        mu: friction coefficient; n_dir: cone edges per contact; torque_scale: ρ [m].
        model: "hard" (point contact with friction) or "soft" (plus torsional friction ``torsion`` [m]).

    Returns:
        (C, E, 6) wrenches, E = n_dir (hard) or 2 n_dir (soft); rows [force; torque / ρ].
    """
    c = np.asarray(contacts, dtype=float).reshape(-1, 3)
    n = np.asarray(inward_normals, dtype=float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    t1, t2 = _tangents(n)
    th = 2.0 * np.pi * np.arange(n_dir) / n_dir
    f = n[:, None, :] + mu * (np.cos(th)[None, :, None] * t1[:, None, :] + np.sin(th)[None, :, None] * t2[:, None, :])
    r = (c - np.asarray(centroid, dtype=float))[:, None, :]
    tau = np.cross(np.broadcast_to(r, f.shape), f) / torque_scale
    w = np.concatenate([f, tau], axis=2)  # (C, n_dir, 6)
    if model == "soft":
        twist = np.concatenate([np.zeros_like(n), n * (torsion / torque_scale)], axis=1)[:, None, :]
        w = np.concatenate([w + twist, w - twist], axis=1)
    elif model != "hard":
        raise ValueError(f"unknown contact model {model!r} (hard | soft)")
    return w
