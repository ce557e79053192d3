"""Grasp filters (paper, "Filtering Pipeline"). Each is vectorised over a :class:`GraspSet` and returns a
:class:`FilterResult` (mask of passing grasps and a reason per rejected one). World frame, metres.
"""

from __future__ import annotations

import numpy as np

from .contacts import closing_local
from .types import FilterResult, GraspSet

Z_WORLD = np.array([0.0, 0.0, 1.0])


def approach_filter(grasps: GraspSet, frontal: np.ndarray, theta_dot: float = 0.7) -> FilterResult:
    """Pass iff a·f >= theta_dot; a = approach (pose z), f = unit frontal direction camera → fruit."""
    f = np.asarray(frontal, dtype=float)
    f = f / np.linalg.norm(f)
    dots = grasps.approach @ f
    return FilterResult.from_mask("approach", dots >= theta_dot, lambda i: f"a·f = {dots[i]:.3f} < {theta_dot}")


def vertical_filter(grasps: GraspSet, theta_vert: float = 0.5, up: np.ndarray = Z_WORLD) -> FilterResult:
    """Reject iff |x·z_world| > theta_vert; x = jaw-closing axis (pose x)."""
    c = np.abs(grasps.closing @ np.asarray(up, dtype=float))
    return FilterResult.from_mask("vertical", c <= theta_vert, lambda i: f"|x·z| = {c[i]:.3f} > {theta_vert}")


def jaw_lines(grasps: GraspSet, opening: float, line_start: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Jaw segments c ± (w/2) x + t a, t ∈ [line_start, line_start + length] (relative to the jaw centre c).

    Returns:
        starts (G, 2, 3) (left = −x, right = +x) and unit directions (G, 3) (the approach axes).
    """
    c, x, a = grasps.centers, grasps.closing, grasps.approach
    side = np.array([-0.5, 0.5]) * opening
    starts = c[:, None, :] + side[None, :, None] * x[:, None, :] + line_start * a[:, None, :]
    return starts, a


def jaw_clearance(
    grasps: GraspSet, points: np.ndarray, opening: float, line_start: float, length: float, tau: float
) -> np.ndarray:
    """Distance (G,) from each grasp's two jaw segments to the nearest of ``points`` (N, 3) (inf beyond the padded boxes).

    Hierarchical, as in the paper's fast variant: axis-aligned boxes around each jaw segment padded by ``tau``
    reject distant points; exact point-to-segment distances only for the points inside.
    """
    g = len(grasps)
    out = np.full(g, np.inf)
    if g == 0 or len(points) == 0:
        return out
    starts, a = jaw_lines(grasps, opening, line_start, length)
    ends = starts + length * a[:, None, :]
    lo = np.minimum(starts, ends).reshape(-1, 3) - tau  # (2G, 3)
    hi = np.maximum(starts, ends).reshape(-1, 3) + tau
    inside = np.all((points[None, :, :] >= lo[:, None, :]) & (points[None, :, :] <= hi[:, None, :]), axis=2)
    seg, pt = np.nonzero(inside)  # candidate (segment, point) pairs
    if seg.size == 0:
        return out
    s0 = starts.reshape(-1, 3)[seg]
    ad = np.repeat(a, 2, axis=0)[seg]
    v = points[pt] - s0
    t = np.clip(np.einsum("ij,ij->i", v, ad), 0.0, length)
    d = np.linalg.norm(v - t[:, None] * ad, axis=1)
    per_seg = np.full(2 * g, np.inf)
    np.minimum.at(per_seg, seg, d)
    return per_seg.reshape(g, 2).min(axis=1)


def clearance_filter(
    grasps: GraspSet,
    points: np.ndarray,
    opening: float = 0.06,
    line_start: float = -0.10,
    length: float = 0.2,
    tau: float = 0.005,
) -> FilterResult:
    """Pass iff no cloud point lies within ``tau`` of either jaw line (paper Eq. jaw_clearance, strict ``> tau``)."""
    d = jaw_clearance(grasps, np.asarray(points, dtype=float), opening, line_start, length, tau)
    return FilterResult.from_mask("clearance", d > tau, lambda i: f"a point {d[i] * 1000:.1f} mm from a jaw (<= {tau * 1000:.1f} mm)")


def closing_region_mask(
    grasps: GraspSet, points: np.ndarray, half_width: float, half_height: float, half_depth: float, local: np.ndarray | None = None
) -> np.ndarray:
    """(G, N) True where a point lies in the closing region: the box |x| <= half_width, |y| <= half_height,
    |z| <= half_depth in each grasp frame (between the open jaws, around the jaw centre)."""
    q = closing_local(grasps, points) if local is None else local
    return (np.abs(q[:, :, 0]) <= half_width) & (np.abs(q[:, :, 1]) <= half_height) & (np.abs(q[:, :, 2]) <= half_depth)


def local_uncertainty(grasps: GraspSet, points: np.ndarray, u: np.ndarray, half_width: float, half_height: float,
                      half_depth: float, local: np.ndarray | None = None) -> np.ndarray:
    """U_local (G,): mean u_n over the closing region's points (paper Eq. local_variability); NaN when empty."""
    mask = closing_region_mask(grasps, points, half_width, half_height, half_depth, local)
    cnt = mask.sum(axis=1)
    tot = mask.astype(float) @ np.asarray(u, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def local_uncertainty_filter(grasps: GraspSet, points: np.ndarray, u: np.ndarray, delta_local: float,
                             half_width: float, half_height: float = 0.008, half_depth: float = 0.008,
                             local: np.ndarray | None = None) -> FilterResult:
    """Pass iff U_local <= delta_local; a grasp whose closing region holds no point is rejected (nothing to grasp)."""
    ul = local_uncertainty(grasps, points, u, half_width, half_height, half_depth, local)
    ok = np.isfinite(ul) & (ul <= delta_local)

    def why(i: int) -> str:
        if not np.isfinite(ul[i]):
            return "no point in the closing region"
        return f"U_local = {ul[i] * 1000:.2f} mm > {delta_local * 1000:.2f} mm"

    return FilterResult.from_mask("local_uncertainty", ok, why)


def global_uncertainty_check(U_global: float, delta_global: float) -> str:
    """'' when U_global <= delta_global (paper Eq. global_filter), else the abstain reason."""
    if not np.isfinite(U_global):
        return "global uncertainty is not finite"
    if U_global > delta_global:
        return f"U_global = {U_global * 1000:.2f} mm > delta_global = {delta_global * 1000:.2f} mm"
    return ""


def apply_chain(grasps: GraspSet, results_fns) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Run filters in order, each on the survivors of the previous ones.

    Args:
        results_fns: sequence of callables ``fn(subset: GraspSet) -> FilterResult``.

    Returns:
        keep (G,) bool, rejected_by (G,) object ('' for kept, else the name of the first failing filter),
        counts per filter. Each filter's detailed reasons stay available on its :class:`FilterResult`.
    """
    g = len(grasps)
    keep = np.ones(g, dtype=bool)
    reasons = np.full(g, "", dtype=object)
    counts: dict[str, int] = {}
    for fn in results_fns:
        idx = np.flatnonzero(keep)
        if idx.size == 0:
            break
        r = fn(grasps.subset(idx))
        rej = idx[~r.mask]
        keep[rej] = False
        reasons[rej] = r.name
        counts[r.name] = counts.get(r.name, 0) + int(rej.size)
    return keep, reasons, counts
