"""Force-closure ε: radius of the largest origin-centred ball inside the convex hull of a wrench set.

Two ways:

* :func:`epsilon_exact` — qhull of the whole set, ε = min over facets of the distance to the origin (paper's
  ``min_j |d_j| / ||n_j||``). Exact but explodes with size: 3,200 six-dimensional wrenches of 200 grasps take
  ~80 s and 2.6 M facets.
* :func:`epsilon_bracket` — an active-set scheme with a certificate. A subset S of the wrenches (the extreme
  ones in a fixed set of directions) gives a hull inside the full one, so ε(S) is a lower bound. For any unit
  direction u, the support h(u) = max_i w_i·u is an upper bound (a ball of radius r inside the hull has
  r u in the hull). Checking h at the normals of S's nearest facets either certifies them as facets of the
  full hull (then lower = upper: exact) or finds wrenches beyond them, which join S. The result is the lower
  bound (conservative) with the upper bound beside it; ``exact`` says they met within ``tol``.

Degenerate sets (rank < 6: e.g. one two-contact hard grasp, whose wrenches span 5 dimensions) and sets whose
hull misses the origin give ε = 0 with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

DIM = 6


@dataclass(frozen=True)
class EpsilonResult:
    """ε of one wrench set.

    Attributes:
        eps: certified lower bound (the exact value when ``exact``) [dimensionless].
        upper: upper bound (min support over the directions tried).
        exact: lower and upper agree within tolerance (or ε = 0 is certified).
        reason: '' when ε > 0, else why it is 0.
        n_points: wrenches in the set; n_hull_points: wrenches in the last hull computed; iterations: hulls built.
    """

    eps: float
    upper: float
    exact: bool
    reason: str
    n_points: int
    n_hull_points: int = 0
    iterations: int = 0
    normals: np.ndarray | None = None  # (F, 6) unit normals of the nearest facets found (warm start for similar sets)


def _directions(n: int) -> np.ndarray:
    """Fixed unit directions in 6-D: ±axes plus ``n`` deterministic quasi-random ones, (2·6 + n, 6)."""
    rng = np.random.default_rng(20240601)
    u = rng.normal(size=(n, DIM))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.vstack([np.eye(DIM), -np.eye(DIM), u])


_DIR_CACHE: dict[int, np.ndarray] = {}


def support_directions(n: int) -> np.ndarray:
    if n not in _DIR_CACHE:
        _DIR_CACHE[n] = _directions(n)
    return _DIR_CACHE[n]


def _rank(w: np.ndarray) -> int:
    """Numerical rank of the (n, 6) set, from the eigenvalues of the 6×6 Gram matrix."""
    ev = np.clip(np.linalg.eigvalsh(w.T @ w), 0.0, None)
    s = np.sqrt(ev)
    return int((s > 1e-7 * max(s.max(), 1e-300)).sum())


def _precheck(w: np.ndarray) -> EpsilonResult | None:
    n = w.shape[0]
    if n == 0:
        return EpsilonResult(0.0, 0.0, True, "no wrenches (no grasp retained)", 0)
    if not np.all(np.isfinite(w)):
        return EpsilonResult(0.0, 0.0, True, "non-finite wrenches", n)
    if n <= DIM:
        return EpsilonResult(0.0, 0.0, True, f"{n} wrenches cannot enclose the origin in 6-D (need >= 7)", n)
    r = _rank(w)
    if r < DIM:
        return EpsilonResult(0.0, 0.0, True, f"degenerate wrench space (rank {r} < 6)", n)
    return None


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    return h.equations[:, :-1], h.equations[:, -1]


def epsilon_exact(wrenches: np.ndarray) -> EpsilonResult:
    """ε from the qhull of all ``wrenches`` (n, 6). Exact; cost grows steeply with n (use for checks)."""
    w = np.asarray(wrenches, dtype=float).reshape(-1, DIM)
    pre = _precheck(w)
    if pre is not None:
        return pre
    eq = _hull(w)
    if eq is None:
        return EpsilonResult(0.0, 0.0, True, "degenerate wrench space (qhull failed)", w.shape[0])
    _, b = eq
    if np.any(b >= 0):
        return EpsilonResult(0.0, 0.0, True, "origin outside the wrench hull", w.shape[0], w.shape[0], 1)
    e = float(-b.max())
    return EpsilonResult(e, e, True, "", w.shape[0], w.shape[0], 1)


def epsilon_bracket(
    wrenches: np.ndarray,
    n_directions: int = 12,
    max_iter: int = 5,
    tol: float = 1e-6,
    facets_per_iter: int = 8,
    extra_directions: np.ndarray | None = None,
) -> EpsilonResult:
    """ε of ``wrenches`` (n, 6) bracketed by an active-set subset hull (lower) and support values (upper).

    Args:
        n_directions: quasi-random support directions (plus the 12 axis directions) seeding the subset.
        max_iter: subset hulls built at most; tol: stop when upper − lower <= tol.
        facets_per_iter: nearest facets whose normals are checked against the full set per iteration.
        extra_directions: (E, 6) unit directions added to the seeds, e.g. ``normals`` of a similar set's result.

    Returns:
        :class:`EpsilonResult`; ``eps`` is the certified lower bound.
    """
    w = np.asarray(wrenches, dtype=float).reshape(-1, DIM)
    n = w.shape[0]
    pre = _precheck(w)
    if pre is not None:
        return pre
    dirs = support_directions(n_directions)
    if extra_directions is not None and len(extra_directions):
        dirs = np.vstack([dirs, np.asarray(extra_directions, dtype=float).reshape(-1, DIM)])
    proj = w @ dirs.T  # (n, D)
    h_dirs = proj.max(axis=0)
    upper = float(h_dirs.min())
    if upper <= tol:
        return EpsilonResult(0.0, max(upper, 0.0), True, "origin outside the wrench hull (a support value <= 0)", n)
    active = np.zeros(n, dtype=bool)
    active[np.unique(proj.argmax(axis=0))] = True
    lower = 0.0
    it = 0
    reason = ""
    normals = None
    while it < max_iter:
        it += 1
        eq = _hull(w[active]) if active.sum() > DIM else None
        if eq is None:
            # too few or flat: widen the subset with the extremes of negated / mixed directions
            extra = np.unique((w @ (-dirs[::-1]).T).argmax(axis=0))
            before = active.sum()
            active[extra] = True
            if active.sum() == before:
                active[:] = True
            continue
        a, b = eq
        order = np.argsort(b)[::-1]  # facets nearest the origin (largest b) first
        check = order[:facets_per_iter]
        normals = a[check]
        hs = w @ a[check].T  # (n, F)
        h = hs.max(axis=0)
        if b[order[0]] >= 0:  # origin outside (or on) the subset hull
            lower = 0.0
            j = check[0]
            if h[0] <= -b[j] + tol:
                return EpsilonResult(0.0, 0.0, True, "origin outside the wrench hull", n, int(active.sum()), it)
        else:
            lower = float(-b[order[0]])
            upper = min(upper, float(h.min()))
        if upper - lower <= tol and lower > 0:
            return EpsilonResult(lower, upper, True, "", n, int(active.sum()), it, normals)
        beyond = h > -b[check] + tol
        if not beyond.any():
            # the nearest facets are facets of the full hull
            return EpsilonResult(lower, max(lower, min(upper, float(h.min()))), True, "", n, int(active.sum()), it, normals)
        before = int(active.sum())
        active[np.unique(hs[:, beyond].argmax(axis=0))] = True
        if int(active.sum()) == before:
            break
    if lower <= 0:
        reason = "origin not enclosed by the subset hull within the iteration budget"
    return EpsilonResult(lower, max(upper, lower), abs(upper - lower) <= tol, reason, n, int(active.sum()), it, normals)


def epsilon(wrenches: np.ndarray, exact: bool = False, **kw) -> EpsilonResult:
    """ε of a wrench set: :func:`epsilon_exact` when ``exact`` else :func:`epsilon_bracket` (``kw`` passed on)."""
    return epsilon_exact(wrenches) if exact else epsilon_bracket(wrenches, **kw)
