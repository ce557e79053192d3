"""Surface normals of a fruit cloud from nearest neighbours, oriented outward from the centroid."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def estimate_normals(
    points: np.ndarray, k: int = 12, tree: cKDTree | None = None, view_dir: np.ndarray | None = None
) -> np.ndarray:
    """Unit normals of ``points`` (N, 3) [m]: smallest principal axis of each point's k-neighbourhood.

    Each normal is flipped to point away from the cloud's centroid (fruit are close to star-shaped about it),
    or, when ``view_dir`` (3,) (camera → fruit) is given, towards the camera (for a one-sided partial view,
    whose centroid lies just behind the visible shell).

    Returns:
        (N, 3) unit normals, same frame as ``points``.
    """
    pts = np.asarray(points, dtype=float)
    n = pts.shape[0]
    if n < 3:
        raise ValueError(f"need at least 3 points for normals, got {n}")
    kk = int(min(k, n))
    tree = tree if tree is not None else cKDTree(pts)
    _, idx = tree.query(pts, k=kk)
    nb = pts[idx]  # (N, k, 3)
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    normals = vecs[:, :, 0]
    if view_dir is not None:
        flip = normals @ np.asarray(view_dir, dtype=float) > 0
    else:
        flip = np.einsum("ij,ij->i", normals, pts - pts.mean(axis=0)) < 0
    normals[flip] *= -1.0
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def neighbour_indices(points: np.ndarray, k: int = 12) -> np.ndarray:
    """(N, k) indices of each point's k nearest neighbours (itself included), by a KD-tree."""
    pts = np.asarray(points, dtype=float)
    kk = int(min(k, pts.shape[0]))
    _, idx = cKDTree(pts).query(pts, k=kk)
    return np.asarray(idx).reshape(pts.shape[0], kk)


def normals_from_neighbours(samples: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Outward unit normals of K point-corresponding clouds ``samples`` (K, N, 3) sharing neighbourhoods ``idx`` (N, k).

    Each cloud's normals use its own coordinates over the shared neighbour sets (e.g. found once on the mean
    completion), so K KD-trees are not needed. Returns (K, N, 3).
    """
    s = np.asarray(samples, dtype=float)
    nb = s[:, idx]  # (K, N, k, 3)
    nb = nb - nb.mean(axis=2, keepdims=True)
    cov = np.einsum("knai,knaj->knij", nb, nb)
    normals = smallest_eigvec(cov.reshape(-1, 3, 3)).reshape(s.shape)  # (K, N, 3)
    out = s - s.mean(axis=1, keepdims=True)
    flip = np.einsum("kni,kni->kn", normals, out) < 0
    normals[flip] *= -1.0
    return normals / np.linalg.norm(normals, axis=2, keepdims=True)


def smallest_eigvec(cov: np.ndarray) -> np.ndarray:
    """Unit eigenvectors (M, 3) of the smallest eigenvalue of symmetric PSD matrices ``cov`` (M, 3, 3).

    Closed form (trigonometric eigenvalues, then the largest cross product of two rows of C − λ I), with
    ``numpy.linalg.eigh`` for the near-degenerate cases; ~10x faster than batched eigh.
    """
    c = cov / np.maximum(np.trace(cov, axis1=1, axis2=2), 1e-300)[:, None, None]
    a11, a22, a33 = c[:, 0, 0], c[:, 1, 1], c[:, 2, 2]
    a12, a13, a23 = c[:, 0, 1], c[:, 0, 2], c[:, 1, 2]
    q = (a11 + a22 + a33) / 3.0
    p1 = a12**2 + a13**2 + a23**2
    p2 = (a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2 + 2.0 * p1
    p = np.sqrt(np.maximum(p2 / 6.0, 1e-300))
    b = (c - q[:, None, None] * np.eye(3)) / p[:, None, None]
    r = np.clip(np.linalg.det(b) / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)  # smallest eigenvalue
    m = c - lam[:, None, None] * np.eye(3)
    r0, r1, r2 = m[:, 0], m[:, 1], m[:, 2]
    cands = np.stack([np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)], axis=1)  # (M, 3, 3)
    norms = np.linalg.norm(cands, axis=2)
    best = norms.argmax(axis=1)
    v = cands[np.arange(len(c)), best]
    nv = norms[np.arange(len(c)), best]
    bad = nv < 1e-6
    out = v / np.where(bad, 1.0, nv)[:, None]
    if bad.any():
        out[bad] = np.linalg.eigh(cov[bad])[1][:, :, 0]
    return out
