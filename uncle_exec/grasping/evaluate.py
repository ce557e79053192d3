"""One cloud through generation, filtering and force-closure quality (the per-completion body of Algorithm 2)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .contacts import closing_local, contact_indices, contact_wrenches
from .epsilon import EpsilonResult, epsilon
from .filters import (
    apply_chain,
    approach_filter,
    clearance_filter,
    local_uncertainty_filter,
    vertical_filter,
)
from .normals import estimate_normals
from .params import DecisionParams
from .sampler import GraspGenerator
from .types import GraspSet


@dataclass
class CloudResult:
    """Grasps and ε of one cloud.

    Attributes:
        candidates: generated grasps; keep: (G,) retained mask; reasons: (G,) first rejection reason ('' kept).
        rejections: filter name -> rejected count. eps: ε of the retained set (None when quality was off).
        timings: seconds for "normals", "generation", "filters", "contacts", "epsilon".
    """

    candidates: GraspSet
    keep: np.ndarray
    reasons: np.ndarray
    rejections: dict[str, int]
    eps: EpsilonResult | None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def retained(self) -> GraspSet:
        return self.candidates.subset(self.keep)


def torque_scale(points: np.ndarray, params: DecisionParams) -> float:
    """ρ [m]: ``params.torque_scale`` or the cloud's RMS distance from its centroid (ε is then scale free)."""
    if params.torque_scale is not None:
        return float(params.torque_scale)
    r = float(np.sqrt(((points - points.mean(axis=0)) ** 2).sum(axis=1).mean()))
    return max(r, 1e-4)


def grasp_wrenches(grasps: GraspSet, points: np.ndarray, normals: np.ndarray, params: DecisionParams) -> tuple[np.ndarray, np.ndarray]:
    """Contact wrenches of each grasp: (G, 2·E, 6) and a (G,) mask of grasps whose jaws touch the cloud.

    Contacts come from stepping the jaws along the closing axis (see :mod:`.contacts`); the force
    direction is the inward nearest-neighbour normal at each contact.
    """
    idx, ok = contact_indices(grasps, points, params.contact_radius)
    if not ok.any():
        return np.zeros((len(grasps), 0, 6)), ok
    rho = torque_scale(points, params)
    cen = points.mean(axis=0)
    ii = np.maximum(idx, 0).reshape(-1)
    w = contact_wrenches(points[ii], -normals[ii], cen, params.mu, params.n_dir, rho, params.contact_model, params.torsion)
    e = w.shape[1]
    return w.reshape(len(grasps), 2 * e, 6), ok


def grasp_quality(grasps: GraspSet, points: np.ndarray, normals: np.ndarray, params: DecisionParams,
                  warm: np.ndarray | None = None) -> EpsilonResult:
    """ε of a retained grasp set on ``points``: one combined wrench space (paper) or the best single grasp."""
    if len(grasps) == 0:
        return EpsilonResult(0.0, 0.0, True, "no grasp retained", 0)
    w, ok = grasp_wrenches(grasps, points, normals, params)
    if not ok.any():
        return EpsilonResult(0.0, 0.0, True, "no retained grasp touches the cloud", 0)
    w = w[ok]
    kw = dict(n_directions=params.eps_directions, max_iter=params.eps_max_iter, tol=params.eps_tol)
    if params.eps_mode == "combined":
        if params.eps_exact:
            return epsilon(w.reshape(-1, 6), exact=True)
        return epsilon(w.reshape(-1, 6), extra_directions=warm, **kw)
    best: EpsilonResult | None = None
    for wg in w:
        r = epsilon(wg, exact=True)  # small sets (2·E wrenches): exact hull is cheap
        if best is None or r.eps > best.eps:
            best = r
    assert best is not None
    if best.eps <= 0:
        best = EpsilonResult(0.0, best.upper, True, f"no single grasp is force closure ({best.reason})", best.n_points)
    return best


def evaluate_cloud(
    points: np.ndarray,
    frontal: np.ndarray,
    generator: GraspGenerator,
    params: DecisionParams,
    rng: np.random.Generator,
    geometric: bool,
    u: np.ndarray | None = None,
    quality: bool = True,
    warm: np.ndarray | None = None,
    normals: np.ndarray | None = None,
    partial_view: bool = False,
) -> CloudResult:
    """Generate M grasps on ``points`` (N, 3) world, filter them, and score the retained set.

    Filters in order (cheap first): approach, vertical, [local uncertainty when ``u`` (N,) is given], jaw
    clearance. ``geometric`` = False skips the three geometric ones. ``normals`` (N, 3): precomputed outward
    normals (else estimated here from k nearest neighbours; ``partial_view`` orients them towards the camera).
    """
    t = {}
    t0 = time.perf_counter()
    if normals is None:
        view = frontal if partial_view else None
        normals = estimate_normals(points, params.normal_neighbours, cKDTree(points), view_dir=view)
    t1 = time.perf_counter()
    t["normals"] = t1 - t0
    cands = generator.generate(points, normals, params.m, rng)
    t2 = time.perf_counter()
    t["generation"] = t2 - t1
    fns = []
    if geometric:
        fns += [lambda g: approach_filter(g, frontal, params.theta_dot), lambda g: vertical_filter(g, params.theta_vert)]
    if u is not None:
        fns.append(
            lambda g: local_uncertainty_filter(
                g, points, u, params.delta_local, params.jaw_opening / 2, params.region_half_height, params.region_half_depth
            )
        )
    if geometric:
        fns.append(lambda g: clearance_filter(g, points, params.jaw_opening, params.jaw_line_start, params.jaw_length, params.tau))
    keep, reasons, counts = apply_chain(cands, fns)
    t3 = time.perf_counter()
    t["filters"] = t3 - t2
    eps = None
    if quality:
        eps = grasp_quality(cands.subset(keep), points, normals, params, warm)
    t["epsilon"] = time.perf_counter() - t3
    return CloudResult(cands, keep, reasons, counts, eps, t)


__all__ = ["CloudResult", "evaluate_cloud", "grasp_quality", "grasp_wrenches", "torque_scale", "closing_local"]
