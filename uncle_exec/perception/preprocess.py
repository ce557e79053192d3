"""RGB-D instance point-cloud preprocessing (paper, appendix "RGB-D Instance Point-Cloud Preprocessing").

Steps, each a small function on plain arrays:

1. :func:`filter_depth` — 5×5 median filter on the depth image (OpenCV), invalid pixels (0, NaN, inf) marked.
2. :func:`backproject` — ``p = d · K⁻¹ [u, v, 1]ᵀ`` for valid pixels (camera frame, OpenCV axes).
3. :func:`voxel_downsample` — voxel centroids of voxels with at least ``n_min`` points.
4. :func:`extract_instance` — keep points whose projection ``π_K(p)`` falls inside an instance mask.
5. :func:`remove_outliers` — statistical outlier removal (open3d neighbour statistics, then a
   3 σ cut on the distance to the cloud's median point, as the paper's implementation describes).

Voxel size: the paper's ``v_s = 0.05 m`` with ``n_min = 30`` is larger than a whole strawberry
(25–45 mm long), so it would turn each fruit into at most a couple of points. The defaults here are
``v_s = 1.25 mm`` and ``n_min = 2``: 1.25 mm is ≤ 1/20 of the smallest fruit width, so the shape survives
with ~600–900 points per visible fruit, enough that a fruit 87 % hidden by the synthetic leaf (the paper's
α = 0.4 level) still keeps ~100 points. At the working distances (0.39–0.61 m from the mast camera; a
D435i-like 615 px focal length gives 0.6–1.0 mm pixels) a front-facing surface fills a 1.25 mm voxel with
1.6–4 pixels, so the support threshold of 2 drops isolated flying pixels but keeps real surface.
(2 mm voxels gave ~300 points, and α = 0.4 left most fruit below the decision's 30-point minimum.)
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..geometry import transform_points


@dataclass(frozen=True)
class PreprocessParams:
    """Preprocessing settings (units: pixels, metres).

    Attributes:
        median_ksize: median-filter kernel on depth (paper: 5).
        voxel_size: voxel edge ``v_s`` [m] (see module docstring for why not 0.05 m).
        n_min: minimum number of points per voxel.
        mask_erode_px: instance masks are eroded by this many pixels before extraction, so depth
            pixels mixed with the background by the median filter at silhouettes are not used.
        outlier_neighbors: neighbours for open3d's statistical outlier removal.
        outlier_std: standard-deviation multiplier (paper: 3).
        min_points: fewer points than this after preprocessing means "not observed".
    """

    median_ksize: int = 5
    voxel_size: float = 0.00125
    n_min: int = 2
    mask_erode_px: int = 1
    outlier_neighbors: int = 16
    outlier_std: float = 3.0
    min_points: int = 10


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """(H,W) bool: depth finite and > 0."""
    d = np.asarray(depth)
    return np.isfinite(d) & (d > 0)


def filter_depth(depth: np.ndarray, ksize: int = 5) -> np.ndarray:
    """Median-filter a metric depth image; invalid pixels stay invalid (0).

    Args:
        depth: (H,W) float depth [m]; 0 / NaN / inf are invalid.
        ksize: odd kernel size (3 or 5: OpenCV float32 median supports only these).

    Returns:
        (H,W) float32 filtered depth [m], 0 where invalid (the input pixel was invalid or the
        filtered value is not positive).
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2 or d.size == 0:
        raise ValueError(f"depth must be a non-empty (H, W) array, got shape {d.shape}")
    if ksize not in (1, 3, 5):
        raise ValueError(f"median kernel must be 1, 3 or 5 for float depth, got {ksize}")
    valid = valid_depth_mask(d)
    clean = np.where(valid, d, 0.0).astype(np.float32)
    out = clean if ksize == 1 else cv2.medianBlur(clean, ksize)
    return np.where(valid & (out > 0), out, 0.0).astype(np.float32)


def backproject(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Back-project valid depth pixels into the camera frame (x right, y down, z forward).

    Args:
        depth: (H,W) depth [m], invalid = 0 / NaN / inf.
        K: (3,3) intrinsics.
        mask: optional (H,W) bool; only these pixels are used.

    Returns:
        ``(points_cam (N,3) float64 [m], pixels (N,2) int (u, v))``.
    """
    d = np.asarray(depth, dtype=np.float64)
    valid = valid_depth_mask(d)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    v, u = np.nonzero(valid)
    z = d[v, u]
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    pts = np.column_stack([(u - cx) * z / fx, (v - cy) * z / fy, z])
    return pts, np.column_stack([u, v])


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection ``π_K`` of (N,3) camera-frame points to (N,2) pixel coordinates (u, v)."""
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    z = np.where(p[:, 2] > 0, p[:, 2], np.nan)
    return np.column_stack([K[0, 0] * p[:, 0] / z + K[0, 2], K[1, 1] * p[:, 1] / z + K[1, 2]])


def voxel_downsample(points: np.ndarray, voxel_size: float, n_min: int = 1) -> np.ndarray:
    """Voxel-grid downsampling with minimum support (appendix eqs. voxel assignment / centroid).

    Voxel index ``⌊p / v_s⌋`` per axis; each voxel with ``≥ n_min`` points is replaced by its centroid.
    Vectorised with ``np.unique`` (open3d's ``voxel_down_sample`` has no support threshold).
    Output order is by voxel index, so the result is deterministic.

    Args:
        points: (N,3) [m], finite.
        voxel_size: ``v_s`` > 0 [m].
        n_min: minimum point support ≥ 1.

    Returns:
        (M,3) voxel centroids (M = 0 for an empty input or when no voxel has enough support).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if voxel_size <= 0 or n_min < 1:
        raise ValueError(f"voxel_size must be > 0 and n_min >= 1, got {voxel_size}, {n_min}")
    if len(pts) == 0:
        return pts.copy()
    idx = np.floor(pts / voxel_size).astype(np.int64)
    _, inverse, counts = np.unique(idx, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, pts)
    keep = counts >= n_min
    return sums[keep] / counts[keep, None]


def extract_instance(points_cam: np.ndarray, K: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Points of ``points_cam`` (N,3) whose projection lies inside ``mask`` (H,W) bool; returns (M,3)."""
    pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return pts.copy()
    uv = project(pts, K)
    h, w = mask.shape
    ok = np.all(np.isfinite(uv), axis=1)
    ui = np.full(len(pts), -1, dtype=np.int64)
    vi = np.full(len(pts), -1, dtype=np.int64)
    ui[ok] = np.floor(uv[ok, 0] + 0.5).astype(np.int64)
    vi[ok] = np.floor(uv[ok, 1] + 0.5).astype(np.int64)
    ok &= (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    inside = np.zeros(len(pts), dtype=bool)
    inside[ok] = mask[vi[ok], ui[ok]]
    return pts[inside]


def erode_mask(mask: np.ndarray, px: int) -> np.ndarray:
    """Erode a (H,W) bool mask by ``px`` pixels (square structuring element); ``px = 0`` returns a copy."""
    m = np.asarray(mask, dtype=bool)
    if px <= 0:
        return m.copy()
    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.erode(m.astype(np.uint8), kernel).astype(bool)


def remove_outliers(points: np.ndarray, neighbors: int = 16, std_ratio: float = 3.0) -> np.ndarray:
    """Statistical outlier removal; returns the (M,3) inliers.

    Two passes: open3d ``remove_statistical_outlier`` (a point whose mean distance to its
    ``neighbors`` nearest neighbours exceeds the cloud's mean by ``std_ratio`` σ is dropped), then a
    robust cut on the distance to the cloud's median point (beyond median + ``std_ratio`` σ, σ from the
    median absolute deviation), which removes small detached clusters the neighbour test keeps.
    Clouds with fewer than ``neighbors + 1`` points skip the neighbour pass.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) > neighbors + 1:
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, idx = pcd.remove_statistical_outlier(nb_neighbors=neighbors, std_ratio=std_ratio)
        pts = pts[np.sort(np.asarray(idx, dtype=np.int64))]
    if len(pts) >= 4:
        dist = np.linalg.norm(pts - np.median(pts, axis=0), axis=1)
        med = np.median(dist)
        sigma = 1.4826 * np.median(np.abs(dist - med))
        if sigma > 0:
            pts = pts[dist <= med + std_ratio * sigma]
    return pts


def cam_to_world(points_cam: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """(N,3) camera-frame points → world frame with the OpenCV-axes camera pose (4,4)."""
    return transform_points(T_world_cam, points_cam)
