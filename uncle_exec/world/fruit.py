"""Procedural strawberry shapes.

A strawberry is a surface of revolution around the fruit's z axis, optionally flattened into an
elliptic cross-section ("wedge") and perturbed by low-order angular harmonics so no two fruit are
identical.

Fruit frame: origin at the calyx (the attachment point of the peduncle), +z up, the body hangs
along -z, the tip at z = -length. Units: metres, kilograms.

Radial profile along the normalised depth ``s = -z / length`` in [0, 1]::

    r(s) = R * g(s) / max(g),   g(s) = s**p * (1 - s)**q

``p`` < 1 gives the flat shoulder under the calyx, ``q`` sets the tip: q ≈ 1 a cone tip (conical,
wedge), q < 1 a blunt, rounded tip (globose). The widest section is at s* = p / (p + q).

Masses come from the closed mesh volume times :data:`DENSITY` (strawberry flesh ≈ 0.95 g/cm³).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

FruitKind = Literal["conical", "wedge", "globose"]
KINDS: tuple[FruitKind, ...] = ("conical", "wedge", "globose")

DENSITY = 950.0  # kg/m^3, strawberry flesh
LENGTH_RANGE = (0.025, 0.045)  # m, calyx to tip
MASS_RANGE = (0.015, 0.025)  # kg
N_THETA = 40  # vertices per ring
N_RINGS = 28  # rings between the two poles

# Per kind: (p range, q range, width/length aspect range, cross-section y/x ratio range)
_KIND_PARAMS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "conical": ((0.28, 0.40), (0.95, 1.15), (0.80, 1.00), (0.93, 1.00)),
    "wedge": ((0.25, 0.35), (0.85, 1.05), (0.85, 1.05), (0.72, 0.85)),
    "globose": ((0.40, 0.55), (0.55, 0.75), (0.95, 1.20), (0.93, 1.00)),
}


@dataclass(frozen=True)
class StrawberryShape:
    """One strawberry's geometry in its fruit frame (see module docstring).

    Attributes:
        kind: "conical", "wedge" or "globose".
        length: calyx-to-tip length [m].
        radius: profile scale R [m] (the x semi-axis of the widest section before harmonics).
        p, q: profile exponents (shoulder, tip).
        y_ratio: cross-section y/x semi-axis ratio (1 round, < 1 flattened wedge).
        harmonics: (k, amplitude, phase) rows of the angular perturbation 1 + Σ a cos(kθ + φ).
        max_radius: largest distance of the surface from the fruit's z axis [m] (derived).
        mass: density × enclosed volume [kg] (derived).
    """

    kind: FruitKind
    length: float
    radius: float
    p: float
    q: float
    y_ratio: float = 1.0
    harmonics: tuple[tuple[int, float, float], ...] = ()
    max_radius: float = field(init=False)
    mass: float = field(init=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown strawberry kind {self.kind!r}; expected one of {KINDS}")
        if not (self.length > 0 and self.radius > 0 and self.p > 0 and self.q > 0 and 0 < self.y_ratio <= 1):
            raise ValueError("strawberry length, radius, p, q must be > 0 and 0 < y_ratio <= 1")
        v, _ = self.mesh()
        object.__setattr__(self, "max_radius", float(np.max(np.hypot(v[:, 0], v[:, 1]))))
        object.__setattr__(self, "mass", float(DENSITY * self.volume()))

    # ----------------------------------------------------------------- mesh
    @cached_property
    def _mesh(self) -> tuple[np.ndarray, np.ndarray]:
        s = np.linspace(0.0, 1.0, N_RINGS + 2)[1:-1]  # interior rings, poles added separately
        # cluster rings near both poles, where the profile changes fastest
        s = 0.5 - 0.5 * np.cos(np.pi * s)
        g = s**self.p * (1.0 - s) ** self.q
        s_star = self.p / (self.p + self.q)
        g_max = s_star**self.p * (1.0 - s_star) ** self.q
        r = self.radius * g / g_max  # (N_RINGS,)
        theta = np.linspace(0.0, 2.0 * np.pi, N_THETA, endpoint=False)
        bump = np.ones_like(theta)
        for k, a, phi in self.harmonics:
            bump = bump + a * np.cos(k * theta + phi)
        x = r[:, None] * bump[None, :] * np.cos(theta)[None, :]
        y = r[:, None] * bump[None, :] * self.y_ratio * np.sin(theta)[None, :]
        z = np.broadcast_to(-s[:, None] * self.length, x.shape)
        ring_v = np.stack([x, y, z], axis=-1).reshape(-1, 3)
        top = np.array([[0.0, 0.0, 0.0]])
        tip = np.array([[0.0, 0.0, -self.length]])
        vertices = np.vstack([top, ring_v, tip])

        n_t = N_THETA
        j = np.arange(n_t)
        jn = (j + 1) % n_t
        faces = []
        # built clockwise from outside, reversed below; ring 0 vertices start at index 1
        faces.append(np.stack([np.zeros(n_t, int), 1 + jn, 1 + j], axis=1))
        for i in range(N_RINGS - 1):
            a = 1 + i * n_t + j
            b = 1 + i * n_t + jn
            c = 1 + (i + 1) * n_t + j
            d = 1 + (i + 1) * n_t + jn
            faces.append(np.stack([a, b, d], axis=1))
            faces.append(np.stack([a, d, c], axis=1))
        last = 1 + (N_RINGS - 1) * n_t
        tip_i = len(vertices) - 1
        faces.append(np.stack([last + j, last + jn, np.full(n_t, tip_i)], axis=1))
        faces_arr = np.vstack(faces)[:, ::-1].astype(np.int64)  # counter-clockwise seen from outside
        vertices.setflags(write=False)
        faces_arr.setflags(write=False)
        return vertices, faces_arr

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Closed, outward-oriented triangle mesh: vertices (V,3) [m] fruit frame, faces (F,3) int64."""
        return self._mesh

    def _triangles(self) -> np.ndarray:
        v, f = self.mesh()
        return v[f]  # (F,3,3)

    def volume(self) -> float:
        """Enclosed volume [m³] (divergence theorem over the closed mesh)."""
        t = self._triangles()
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    @cached_property
    def _centroid(self) -> np.ndarray:
        t = self._triangles()
        det = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2]))  # 6 × signed tetra volume
        c = (det[:, None] * t.sum(axis=1)).sum(axis=0) / (4.0 * det.sum())
        c.setflags(write=False)
        return c

    def centroid(self) -> np.ndarray:
        """Solid centroid (3,) [m] in the fruit frame (uniform density); computed once per shape (the world asks
        for it every physics step)."""
        return self._centroid.copy()

    def inertia(self) -> np.ndarray:
        """Inertia tensor (3,3) [kg m²] about the solid centroid, fruit axes, uniform density ``mass / volume``."""
        t = self._triangles()
        det = np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2]))  # 6 × signed tetra volumes
        s = t.sum(axis=1)
        # second moment ∫ x xᵀ dV of each tetra (origin, a, b, c): det/120 · (Σ v vᵀ + s sᵀ)
        cov = (np.einsum("fki,fkj->ij", t * det[:, None, None], t) + np.einsum("f,fi,fj->ij", det, s, s)) / 120.0
        vol = det.sum() / 6.0
        c = self.centroid()
        cov_c = cov - vol * np.outer(c, c)
        rho = self.mass / vol
        return rho * (np.trace(cov_c) * np.eye(3) - cov_c)

    def surface_area(self) -> float:
        """Surface area [m²]."""
        t = self._triangles()
        return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())

    def surface_points(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` points (n,3) [m] uniformly distributed over the surface (area-weighted), fruit frame."""
        if n < 0:
            raise ValueError(f"number of surface points must be >= 0, got {n}")
        t = self._triangles()
        area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
        idx = rng.choice(len(t), size=n, p=area / area.sum())
        u = rng.random((n, 2))
        su = np.sqrt(u[:, 0])
        w0, w1, w2 = 1.0 - su, su * (1.0 - u[:, 1]), su * u[:, 1]
        tri = t[idx]
        return w0[:, None] * tri[:, 0] + w1[:, None] * tri[:, 1] + w2[:, None] * tri[:, 2]

    def bounding_radius(self) -> float:
        """Radius [m] of the smallest sphere about the solid centroid that contains the mesh."""
        v, _ = self.mesh()
        return float(np.linalg.norm(v - self.centroid(), axis=1).max())


def _profile_integral(p: float, q: float, y_ratio: float) -> float:
    """∫₀¹ π (g/g_max)² y_ratio ds: volume of a shape with length 1 and radius 1."""
    s = np.linspace(0.0, 1.0, 2001)
    g = s**p * (1.0 - s) ** q
    s_star = p / (p + q)
    g_max = s_star**p * (1.0 - s_star) ** q
    f2 = (g / g_max) ** 2
    return float(np.pi * y_ratio * np.sum(0.5 * (f2[1:] + f2[:-1]) * np.diff(s)))


def sample_shape(rng: np.random.Generator, kind: FruitKind | None = None) -> StrawberryShape:
    """Draw a realistic strawberry (25–45 mm long, 15–25 g) deterministically from ``rng``.

    Args:
        rng: the only source of randomness.
        kind: force a kind; by default conical 50 %, wedge 25 %, globose 25 %.
    """
    if kind is None:
        kind = KINDS[int(rng.choice(3, p=[0.5, 0.25, 0.25]))]
    if kind not in KINDS:
        raise ValueError(f"unknown strawberry kind {kind!r}; expected one of {KINDS}")
    pr, qr, ar, yr = _KIND_PARAMS[kind]
    lo_m, hi_m = MASS_RANGE
    for _ in range(1000):
        p = rng.uniform(*pr)
        q = rng.uniform(*qr)
        aspect = rng.uniform(*ar)  # max width / length
        y_ratio = rng.uniform(*yr)
        mass = rng.uniform(lo_m + 0.0008, hi_m - 0.0008)
        n_h = 2
        ks = rng.choice([2, 3, 4, 5], size=n_h, replace=False)
        amps = rng.uniform(0.0, 0.025, size=n_h)
        phases = rng.uniform(0.0, 2 * np.pi, size=n_h)
        # m = rho * I * R^2 * L with R = aspect * L / 2  =>  L^3 = m / (rho * I * aspect^2 / 4)
        integral = _profile_integral(p, q, y_ratio)
        length = (mass / (DENSITY * integral * aspect**2 / 4.0)) ** (1.0 / 3.0)
        if not (LENGTH_RANGE[0] + 5e-4 <= length <= LENGTH_RANGE[1] - 5e-4):
            continue
        shape = StrawberryShape(
            kind=kind,
            length=float(length),
            radius=float(aspect * length / 2.0),
            p=float(p),
            q=float(q),
            y_ratio=float(y_ratio),
            harmonics=tuple((int(k), float(a), float(ph)) for k, a, ph in zip(ks, amps, phases)),
        )
        if lo_m <= shape.mass <= hi_m:
            return shape
    raise RuntimeError("could not draw a strawberry within the size and mass ranges")  # pragma: no cover
