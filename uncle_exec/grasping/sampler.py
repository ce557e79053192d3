"""Grasp generation: a :class:`GraspGenerator` protocol, the project's antipodal sampler and the centroid grasp.

The sampler stands in for Contact-GraspNet (whose weights are not available here) and emits grasps in its
convention: x = jaw-closing axis, z = approach, y = z × x; see :mod:`uncle_exec.grasping.types`.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .types import GraspSet

Z_WORLD = np.array([0.0, 0.0, 1.0])


class GraspGenerator(Protocol):
    """Anything that proposes grasps on one fruit cloud."""

    def generate(self, points: np.ndarray, normals: np.ndarray, m: int, rng: np.random.Generator) -> GraspSet:
        """Up to ``m`` grasps on ``points`` (N, 3) world with outward ``normals`` (N, 3)."""
        ...


def frames_from_axes(x: np.ndarray, z: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(G, 4, 4) poses from closing axes ``x`` (G, 3) and approach axes ``z`` (G, 3) (made orthonormal, z kept)."""
    z = z / np.linalg.norm(z, axis=1, keepdims=True)
    x = x - np.einsum("ij,ij->i", x, z)[:, None] * z
    x = x / np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    g = x.shape[0]
    poses = np.tile(np.eye(4), (g, 1, 1))
    poses[:, :3, 0] = x
    poses[:, :3, 1] = y
    poses[:, :3, 2] = z
    poses[:, :3, 3] = origin
    return poses


def concat(a: GraspSet, b: GraspSet) -> GraspSet:
    """Grasps of ``a`` then ``b``."""
    if len(a) == 0:
        return b
    if len(b) == 0:
        return a
    return GraspSet(np.concatenate([a.poses, b.poses]), np.concatenate([a.widths, b.widths]),
                    np.concatenate([a.scores, b.scores]), np.concatenate([a.contacts, b.contacts]))


def outer_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(S, T) dot products of rows of ``a`` (S, 3) and ``b`` (T, 3), elementwise (no BLAS threads)."""
    return a[:, 0:1] * b[None, :, 0] + a[:, 1:2] * b[None, :, 1] + a[:, 2:3] * b[None, :, 2]


def _perpendicular_basis(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (G, 3) spanning the plane perpendicular to each unit ``x`` (G, 3)."""
    helper = np.where(np.abs(x[:, 2:3]) < 0.9, Z_WORLD, np.array([1.0, 0.0, 0.0]))
    e1 = np.cross(helper, x)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(x, e1)
    return e1, e2


class AntipodalSampler:
    """Antipodal / surface-normal grasp sampler.

    For a random seed point a with outward normal n_a, the opposite contact b is the cloud point within
    ``line_radius`` of the inward ray a − s n_a that lies farthest along it (s ≤ ``max_width``). The pair
    is kept when both contacts lie inside the friction cone of the line a→b (angle ≤ atan μ) and
    ``min_width`` ≤ |b − a| ≤ ``max_width``. Score = mean of the two cosines (antipodality, 1 = perfect).
    The approach axis is drawn uniformly in the plane perpendicular to the closing axis (the sampler,
    like Contact-GraspNet, knows nothing of the camera). Vectorised over seeds; the far-contact search
    runs against at most ``search_points`` randomly chosen cloud points. When fewer than M antipodal pairs
    exist (a one-sided partial view has almost none), the rest are surface-normal grasps (see
    :meth:`_surface_normal`) with scores below 0.5, so antipodal grasps always rank first.
    """

    def __init__(
        self,
        mu: float = 0.5,
        min_width: float = 0.005,
        max_width: float = 0.05,
        line_radius: float = 0.003,
        seed_factor: int = 2,
        search_points: int = 512,
        max_rounds: int = 3,
        surface_normal: bool = True,
    ) -> None:
        self.cos_cone = float(np.cos(np.arctan(mu)))
        self.min_width = float(min_width)
        self.max_width = float(max_width)
        self.line_radius = float(line_radius)
        self.seed_factor = int(seed_factor)
        self.search_points = int(search_points)
        self.max_rounds = int(max_rounds)
        self.surface_normal = bool(surface_normal)

    def generate(self, points: np.ndarray, normals: np.ndarray, m: int, rng: np.random.Generator) -> GraspSet:
        pts = np.asarray(points, dtype=float)
        nrm = np.asarray(normals, dtype=float)
        n = pts.shape[0]
        if n < 2 or m <= 0:
            return GraspSet.empty()
        parts = []
        found_total = 0
        for _ in range(self.max_rounds):
            part = self._round(pts, nrm, self.seed_factor * m, rng)
            parts.append(part)
            found_total += part[0].shape[0]
            if found_total >= m:
                break
        pa, pb, du, cos_a, cos_b, width = (np.concatenate([p[i] for p in parts])[:m] for i in range(6))
        out = self._grasps(pa, pb, du, cos_a, cos_b, width, rng) if pa.shape[0] else GraspSet.empty()
        if self.surface_normal and len(out) < m:
            out = concat(out, self._surface_normal(pts, nrm, m - len(out), rng))
        return out

    def _surface_normal(self, pts: np.ndarray, nrm: np.ndarray, count: int, rng: np.random.Generator) -> GraspSet:
        """Fill-in grasps where no antipodal partner exists (a one-sided partial view): approach along the
        inward normal of a seed point, jaw centre one radius estimate r deep, closing axis random in the
        tangent plane; contacts by stepping the jaws (c ± r x when the closing line meets no point).
        Score = 0.5 · cos(approach, seed → centroid), below any antipodal grasp's."""
        from .contacts import find_contacts

        n = pts.shape[0]
        if n < 3 or count <= 0:
            return GraspSet.empty()
        cen = pts.mean(axis=0)
        q = pts - cen
        _, _, vt = np.linalg.svd(q, full_matrices=False)
        proj = q @ vt[1]
        r = float(np.clip(0.5 * (np.percentile(proj, 98) - np.percentile(proj, 2)), self.min_width / 2, self.max_width / 2))
        seeds = rng.integers(0, n, size=count)
        a = -nrm[seeds]
        e1, e2 = _perpendicular_basis(a)
        phi = rng.uniform(0.0, 2.0 * np.pi, size=count)
        x = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        c = pts[seeds] + r * a
        poses = frames_from_axes(x, a, c)
        g = GraspSet(poses, np.full(count, 2 * r), np.zeros(count), np.zeros((count, 2, 3)))
        contacts, ok = find_contacts(g, pts, self.line_radius)
        synth = np.stack([c - r * x, c + r * x], axis=1)
        contacts = np.where(ok[:, None, None], contacts, synth)
        to_c = cen - pts[seeds]
        to_c /= np.maximum(np.linalg.norm(to_c, axis=1, keepdims=True), 1e-12)
        score = 0.5 * np.clip(np.einsum("ij,ij->i", a, to_c), 0.0, 1.0)
        width = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=1)
        return GraspSet(poses, width, score, contacts)

    def _round(self, pts: np.ndarray, nrm: np.ndarray, n_seeds: int, rng: np.random.Generator):
        """One vectorised round: antipodal pairs found from ``n_seeds`` random seeds."""
        n = pts.shape[0]
        seeds = rng.integers(0, n, size=n_seeds)
        targets = rng.choice(n, size=min(self.search_points, n), replace=False) if n > self.search_points else np.arange(n)
        pa = pts[seeds].astype(np.float32)  # (S, 3)
        na = nrm[seeds].astype(np.float32)
        pt = pts[targets].astype(np.float32)  # (T, 3)
        # distance along the inward ray a − s n_a and squared distance from it (float32, elementwise)
        s = (pa * na).sum(axis=1)[:, None] - outer_dot(na, pt)  # (S, T)
        d2 = (pa * pa).sum(axis=1)[:, None] - 2.0 * outer_dot(pa, pt) + (pt * pt).sum(axis=1)[None, :]
        perp2 = d2 - s * s
        ok = (perp2 <= self.line_radius**2) & (s > self.min_width) & (s <= self.max_width)
        s_masked = np.where(ok, s, -np.inf)
        best = np.argmax(s_masked, axis=1)
        found = np.isfinite(s_masked[np.arange(len(seeds)), best])
        ib = targets[best]
        pa = pts[seeds]
        na = nrm[seeds]
        pb = pts[ib]
        nb = nrm[ib]
        d = pb - pa
        width = np.linalg.norm(d, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            du = d / width[:, None]
        cos_a = -np.einsum("ij,ij->i", na, du)  # inward normal at a vs closing line
        cos_b = np.einsum("ij,ij->i", nb, du)  # outward normal at b vs closing line
        good = found & (width >= self.min_width) & (width <= self.max_width)
        good &= (cos_a >= self.cos_cone) & (cos_b >= self.cos_cone)
        keep = np.flatnonzero(good)
        return pa[keep], pb[keep], du[keep], cos_a[keep], cos_b[keep], width[keep]

    @staticmethod
    def _grasps(pa, pb, du, cos_a, cos_b, width, rng) -> GraspSet:  # noqa: ANN001
        """Poses for the pairs: x = a→b, approach drawn uniformly around x, origin at the midpoint."""
        e1, e2 = _perpendicular_basis(du)
        phi = rng.uniform(0.0, 2.0 * np.pi, size=du.shape[0])
        z = np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
        poses = frames_from_axes(du, z, 0.5 * (pa + pb))
        return GraspSet(poses, width, 0.5 * (cos_a + cos_b), np.stack([pa, pb], axis=1))


def centroid_grasp(points: np.ndarray, frontal: np.ndarray, contact_radius: float = 0.003) -> GraspSet:
    """The "Centroid (Completed)" grasp: jaw centre at the cloud centroid, approach along ``frontal``, jaws horizontal.

    x = normalise(frontal × z_world) (horizontal, perpendicular to the approach); if ``frontal`` is vertical,
    x = world x. Contacts: the cloud's extreme points along ±x among points within ``contact_radius`` of the
    closing line (else the cloud's robust extent along ±x); width = their distance. Score 1.

    Returns:
        A :class:`GraspSet` with one grasp.
    """
    pts = np.asarray(points, dtype=float)
    f = np.asarray(frontal, dtype=float)
    f = f / np.linalg.norm(f)
    c = pts.mean(axis=0)
    x = np.cross(f, Z_WORLD)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    pose = frames_from_axes(x[None], f[None], c[None])
    from .contacts import find_contacts  # local import: contacts depends on this module's types only

    contacts, ok = find_contacts(GraspSet(pose, np.zeros(1), np.ones(1), np.zeros((1, 2, 3))), pts, contact_radius)
    if not ok[0]:
        # no surface point on the closing line (a thin partial shell): the jaws close on the cloud's
        # extent along x, measured robustly (2nd to 98th percentile)
        proj = (pts - c) @ x
        half = 0.5 * float(np.percentile(proj, 98) - np.percentile(proj, 2))
        contacts = np.stack([c - half * x, c + half * x])[None]
    width = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=1)
    return GraspSet(pose, width, np.ones(1), contacts)
