"""A reference completion from a known shape: K noisy copies of the true surface.

Useful where the true fruit is known (simulation ablations, tests, benchmarks): it isolates the decision
layer from completion error. Not a learned model: it ignores the partial cloud apart from its size check.
"""

from __future__ import annotations

import time

import numpy as np

from .types import SampledCompletion


class ShapeCompletion:
    """Completes to ``surface`` (N, 3) world points plus isotropic Gaussian noise.

    Args:
        surface: (N, 3) points on the true fruit surface, world frame [m].
        sigma: per-sample, per-point noise std [m] applied when ``dropout`` is on (MC samples disagree).
        bias_sigma: std [m] of one rigid offset per sample (shape-level disagreement), with dropout only.
    """

    def __init__(self, surface: np.ndarray, sigma: float = 0.001, bias_sigma: float = 0.0) -> None:
        self.surface = np.asarray(surface, dtype=float)
        if self.surface.ndim != 2 or self.surface.shape[1] != 3:
            raise ValueError(f"surface must be (N, 3), got {self.surface.shape}")
        self.sigma = float(sigma)
        self.bias_sigma = float(bias_sigma)

    def complete(self, partial: np.ndarray, k: int = 20, rng: np.random.Generator | None = None,
                 dropout: bool = True) -> SampledCompletion:
        t0 = time.perf_counter()
        p = np.asarray(partial, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
            raise ValueError(f"partial cloud must be (P, 3) with P > 0, got {p.shape}")
        rng = rng or np.random.default_rng(0)
        s = np.broadcast_to(self.surface, (k, *self.surface.shape)).copy()
        if dropout:
            s += rng.normal(scale=self.sigma, size=s.shape)
            if self.bias_sigma > 0:
                s += rng.normal(scale=self.bias_sigma, size=(k, 1, 3))
        return SampledCompletion.from_samples(s, time.perf_counter() - t0)


def synthetic_observation(surface: np.ndarray, frontal: np.ndarray, instance_id: int = 0,
                          keep_fraction: float = 1.0, rng: np.random.Generator | None = None):
    """A ``FruitObservation`` of the side of ``surface`` (N, 3) world that faces a camera looking along ``frontal``.

    Points whose offset from the centroid has a negative component along ``frontal`` are visible; a random
    ``keep_fraction`` of them is kept (a crude occlusion). ``visible_fraction`` = kept / camera-facing points,
    as perception defines it (share of the unoccluded view).
    """
    from ..perception.pipeline import FruitObservation

    pts = np.asarray(surface, dtype=float)
    f = np.asarray(frontal, dtype=float)
    f = f / np.linalg.norm(f)
    c = pts.mean(axis=0)
    vis = pts[(pts - c) @ f < 0]
    n_facing = len(vis)
    if keep_fraction < 1.0:
        rng = rng or np.random.default_rng(0)
        vis = vis[rng.random(len(vis)) < keep_fraction]
    cen = vis.mean(axis=0) if len(vis) else np.full(3, np.nan)
    return FruitObservation(
        instance_id=int(instance_id), observed=len(vis) > 0, reason=None if len(vis) else "no visible points",
        points_world=vis, points_cam=vis.copy(), centroid_world=cen, visible_fraction=len(vis) / max(n_facing, 1),
        frontal=f,
    )
