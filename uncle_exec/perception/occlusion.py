"""Synthetic leaf occlusion of a partial fruit cloud (paper, appendix "Synthetic Leaf Occlusion Modeling").

The model works on a raw point array and needs no simulator:

1. The cloud is expressed in a *view frame* built from the viewing direction ``view_dir``
   (see :func:`view_frame`): ``z`` along the view direction, ``x`` horizontal (image right),
   ``y`` = ``z × x`` (image down). The four *lateral* sides of the cloud's axis-aligned bounding box
   in this frame are the faces ``±x`` and ``±y`` (left / right / top / bottom as the camera sees it).
2. One side (axis ``s ∈ {x, y}``, sign ``σ ∈ {−1, +1}``) is drawn uniformly. The leaf centre
   ``c_leaf`` is the centre of that face; the leaf normal ``n`` points inward (``−σ·e_s``).
3. The leaf is an ellipse in the plane spanned by ``a1`` (the other lateral axis) and ``a2``
   (the view axis ``z``), with semi-axes ``a = α·d`` along ``a1`` and ``b = α_max·a`` along ``a2``.
4. Point ``p`` is removed iff ``(u/a)² + (v/b)² ≤ 1`` and ``|(p − c_leaf)·n| ≤ t_leaf`` with
   ``u = (p − c_leaf)·a1``, ``v = (p − c_leaf)·a2``.

The paper leaves ``d`` and ``t_leaf`` open. The defaults of :class:`LeafModel` were calibrated
(``uncle-exec perception calibrate-occlusion``) so that the removed fractions on voxelised visible
views of the procedural strawberries match the paper's measured levels (0 %, 6.94 %, 28.83 %,
63.12 %, 87.45 % at α = 0, 0.1, 0.2, 0.3, 0.4) with the shipped scenarios' base camera
measured on fruit as the harvest perceives them (``--source scene``: built greenhouse worlds, mast camera
0.39–0.61 m away looking down 11–35°, 1.25 mm voxels, eroded masks): ``d = 0.056 m``, ``t_leaf = 0.027 m``
(fitted with ``--fit`` on 150 views). The fit depends on the viewing geometry and the preprocessing: fruit
rendered alone (``--source isolated``) keep more edge points and fit a larger leaf. The fit depends on the viewing geometry: for a camera
below the fruit looking up, ``d = 0.055 m``, ``t_leaf = 0.030 m`` fit best; re-fit when the camera moves. ``t_leaf``
is close to the fruit width, so at large α the leaf reaches nearly through the fruit.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

#: Removed-point fractions the paper measured at α = 0, 0.1, 0.2, 0.3, 0.4: (mean, std) in [0, 1].
PAPER_ALPHAS: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3, 0.4)
PAPER_REMOVED: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (0.0694, 0.0460),
    (0.2883, 0.1224),
    (0.6312, 0.1586),
    (0.8745, 0.1386),
)

SIDES: tuple[str, ...] = ("+x", "-x", "+y", "-y")


@dataclass(frozen=True)
class LeafModel:
    """Parameters of the synthetic elliptical leaf.

    Attributes:
        d: leaf size scale [m]; the major semi-axis is ``a = α·d``.
        t_leaf: slab half-thickness [m]; a point is occluded only if its distance to the leaf plane
            along the normal is ``≤ t_leaf``. Since the leaf sits on a face of the bounding box and
            all points lie on its inner side, this is how deep into the fruit the leaf reaches.
        alpha_max: the largest occlusion level (paper: 0.4); minor semi-axis ``b = α_max·a``.
    """

    d: float = 0.056
    t_leaf: float = 0.027
    alpha_max: float = 0.4

    def __post_init__(self) -> None:
        for name in ("d", "t_leaf", "alpha_max"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ValueError(f"LeafModel.{name} must be a positive finite number, got {v!r}")

    def semi_axes(self, alpha: float) -> tuple[float, float]:
        """Ellipse semi-axes ``(a, b)`` [m] at occlusion level ``alpha``."""
        a = float(alpha) * self.d
        return a, self.alpha_max * a


@dataclass
class OcclusionResult:
    """Outcome of :func:`apply_leaf_occlusion`.

    Attributes:
        kept: (M,3) points not occluded, same frame as the input.
        removed_mask: (N,) bool, True where a point was removed.
        removed_fraction: removed / N in [0, 1] (0.0 for an empty input).
        side: the drawn side (``"+x"``, ``"-x"``, ``"+y"``, ``"-y"`` of the view frame).
        leaf_center: (3,) leaf centre in the input frame (NaN for an empty input).
        leaf_normal: (3,) unit inward leaf normal in the input frame.
        leaf_axes: (2,3) unit in-plane axes ``a1`` (major) and ``a2`` (minor) in the input frame.
        semi_axes: ``(a, b)`` [m].
        reason: why nothing could be done (empty input), else None.
    """

    kept: np.ndarray
    removed_mask: np.ndarray
    removed_fraction: float
    side: str
    leaf_center: np.ndarray
    leaf_normal: np.ndarray
    leaf_axes: np.ndarray
    semi_axes: tuple[float, float]
    reason: str | None = None


def view_frame(view_dir: np.ndarray) -> np.ndarray:
    """Rotation ``R_world_view`` (3,3) whose columns are the view-frame axes in world coordinates.

    ``z`` = normalised ``view_dir`` (from the camera towards the scene); ``x`` = horizontal image-right
    axis ``(−up) × z`` with world up = +z; ``y = z × x`` (image down). This is the OpenCV camera frame
    of a camera looking along ``view_dir`` with no roll. When ``view_dir`` is (nearly) vertical, world
    +y takes the role of "up".

    Raises:
        ValueError: ``view_dir`` is not a finite non-zero 3-vector.
    """
    v = np.asarray(view_dir, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise ValueError(f"view_dir must be a finite non-zero 3-vector, got {view_dir!r}")
    z = v / np.linalg.norm(v)
    up = np.array([0.0, 0.0, 1.0])
    if abs(z @ up) > 0.99:
        up = np.array([0.0, 1.0, 0.0])
    x = np.cross(-up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def occlusion_mask(
    points_view: np.ndarray, alpha: float, side_index: int, leaf: LeafModel
) -> tuple[np.ndarray, np.ndarray]:
    """Removed-point mask for points already in the view frame.

    Args:
        points_view: (N,3) points in the view frame [m], N ≥ 1, finite.
        alpha: occlusion level ≥ 0.
        side_index: index into :data:`SIDES`.
        leaf: leaf parameters.

    Returns:
        ``(mask (N,) bool, leaf_center_view (3,))``.
    """
    lo, hi = points_view.min(axis=0), points_view.max(axis=0)
    centre = 0.5 * (lo + hi)
    axis = 0 if side_index < 2 else 1  # s: x or y
    sign = 1.0 if side_index % 2 == 0 else -1.0  # sigma
    other = 1 - axis
    c_leaf = centre.copy()
    c_leaf[axis] = hi[axis] if sign > 0 else lo[axis]
    r = points_view - c_leaf
    a, b = leaf.semi_axes(alpha)
    if a <= 0.0:
        return np.zeros(len(points_view), dtype=bool), c_leaf
    u = r[:, other]  # along a1
    v = r[:, 2]  # along a2 (view axis)
    dist = -sign * r[:, axis]  # along the inward normal
    inside = (u / a) ** 2 + (v / b) ** 2 <= 1.0
    return inside & (np.abs(dist) <= leaf.t_leaf), c_leaf


def apply_leaf_occlusion(
    points_world: np.ndarray,
    alpha: float,
    rng: np.random.Generator,
    view_dir: np.ndarray,
    leaf: LeafModel | None = None,
    side: str | None = None,
) -> OcclusionResult:
    """Remove the points of ``points_world`` covered by one synthetic leaf (appendix model).

    Args:
        points_world: (N,3) partial cloud [m], any frame in which ``view_dir`` is expressed (world).
        alpha: occlusion level (paper: 0, 0.1, 0.2, 0.3, 0.4); 0 removes nothing.
        rng: draws the side (one integer per call, also at α = 0, so results stay aligned across α).
        view_dir: (3,) viewing direction (camera → fruit) in the same frame, defines the lateral sides.
        leaf: leaf parameters (default: the calibrated :class:`LeafModel`).
        side: force a side (one of :data:`SIDES`) instead of drawing it.

    Returns:
        :class:`OcclusionResult`; an empty input gives an empty result with ``reason`` set.

    Raises:
        ValueError: points not (N,3) or not finite, ``alpha`` negative / not finite, bad ``side``.
    """
    leaf = leaf or LeafModel()
    pts = np.asarray(points_world, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_world must have shape (N, 3), got {pts.shape}")
    if not np.isfinite(alpha) or alpha < 0:
        raise ValueError(f"alpha must be a finite number >= 0, got {alpha!r}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"points_world holds {int((~np.isfinite(pts)).any(axis=1).sum())} non-finite points")
    if side is not None and side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    R = view_frame(view_dir)
    drawn = int(rng.integers(len(SIDES)))
    side_index = SIDES.index(side) if side is not None else drawn
    axis = 0 if side_index < 2 else 1
    sign = 1.0 if side_index % 2 == 0 else -1.0
    normal = -sign * R[:, axis]
    axes = np.stack([R[:, 1 - axis], R[:, 2]])
    if len(pts) == 0:
        return OcclusionResult(
            kept=pts.copy(),
            removed_mask=np.zeros(0, dtype=bool),
            removed_fraction=0.0,
            side=SIDES[side_index],
            leaf_center=np.full(3, np.nan),
            leaf_normal=normal,
            leaf_axes=axes,
            semi_axes=leaf.semi_axes(alpha),
            reason="empty point cloud: nothing to occlude",
        )
    pv = pts @ R  # world → view frame (rotation only; the box is translation invariant)
    mask, c_view = occlusion_mask(pv, alpha, side_index, leaf)
    frac = float(mask.mean())
    log.debug("leaf occlusion alpha=%.3f side=%s removed %.1f %%", alpha, SIDES[side_index], 100 * frac)
    return OcclusionResult(
        kept=pts[~mask],
        removed_mask=mask,
        removed_fraction=frac,
        side=SIDES[side_index],
        leaf_center=R @ c_view,
        leaf_normal=normal,
        leaf_axes=axes,
        semi_axes=leaf.semi_axes(alpha),
    )


def centroid_shift(points: np.ndarray, kept: np.ndarray, scale: float) -> float:
    """Shift of the partial-cloud centroid caused by occlusion, relative to ``scale``.

    Args:
        points: (N,3) cloud before occlusion.
        kept: (M,3) cloud after occlusion (M ≥ 1; NaN returned for M = 0).
        scale: reference length [m] (e.g. the fruit's max radius); the result is
            ``‖mean(kept) − mean(points)‖ / scale`` (×100 gives the paper's percentage).
    """
    if len(kept) == 0 or len(points) == 0:
        return float("nan")
    return float(np.linalg.norm(kept.mean(axis=0) - points.mean(axis=0)) / scale)
