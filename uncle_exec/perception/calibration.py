"""Calibration of the synthetic-leaf parameters ``d`` and ``t_leaf`` against the paper's removal levels.

Partial views are rendered by ray casting the procedural strawberry meshes
(:mod:`uncle_exec.world.fruit`) with open3d from a harvest-like pinhole camera 0.3–0.5 m away, then
voxelised with the same settings as the RGB-D pipeline (:class:`~.preprocess.PreprocessParams`), so
the removed fractions are those the rest of the stack sees.

Frames: fruit frame (calyx origin, +z up), world z up, camera OpenCV axes (x right, y down, z forward).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..geometry import invert_pose
from .occlusion import PAPER_ALPHAS, PAPER_REMOVED, SIDES, LeafModel, centroid_shift, occlusion_mask, view_frame
from .preprocess import PreprocessParams, voxel_downsample

log = logging.getLogger(__name__)

#: D435i-like colour intrinsics at 640×480 used when no scenario camera is given.
DEFAULT_K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])


@dataclass
class PartialView:
    """One visible partial view of one fruit.

    Attributes:
        points_world: (N,3) visible surface points [m], world frame, voxelised.
        view_dir: (3,) unit direction camera → fruit centroid, world frame.
        max_radius: the fruit's max radius [m] (reference length for centroid shifts).
        T_world_fruit: (4,4) fruit pose.
        T_world_cam: (4,4) camera pose (OpenCV axes).
    """

    points_world: np.ndarray
    view_dir: np.ndarray
    max_radius: float
    T_world_fruit: np.ndarray
    T_world_cam: np.ndarray


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenCV-axes camera pose (4,4) at ``eye`` looking at ``target`` with no roll (world z up)."""
    T = np.eye(4)
    T[:3, :3] = view_frame(np.asarray(target, float) - np.asarray(eye, float))
    T[:3, 3] = eye
    return T


def raycast_mesh(
    vertices_world: np.ndarray,
    faces: np.ndarray,
    T_world_cam: np.ndarray,
    K: np.ndarray,
    roi: tuple[int, int, int, int],
) -> np.ndarray:
    """First hits of the pixel rays of ``roi`` = (u0, v0, u1, v1) (exclusive ends) on a mesh.

    Returns:
        (N,3) world-frame hit points [m] (rays that miss are dropped).
    """
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(vertices_world, np.float32)), o3d.core.Tensor(np.asarray(faces, np.uint32))
    )
    u0, v0, u1, v1 = roi
    uu, vv = np.meshgrid(np.arange(u0, u1, dtype=float), np.arange(v0, v1, dtype=float))
    pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
    dirs_cam = pix @ np.linalg.inv(K).T
    dirs = dirs_cam @ T_world_cam[:3, :3].T
    origins = np.broadcast_to(T_world_cam[:3, 3], dirs.shape)
    rays = o3d.core.Tensor(np.hstack([origins, dirs]).astype(np.float32))
    t = scene.cast_rays(rays)["t_hit"].numpy().astype(np.float64)
    hit = np.isfinite(t)
    return origins[hit] + t[hit, None] * dirs[hit]


def sample_partial_views(
    n: int,
    rng: np.random.Generator,
    K: np.ndarray = DEFAULT_K,
    image_size: tuple[int, int] = (640, 480),
    distance: tuple[float, float] = (0.39, 0.61),
    elevation_deg: tuple[float, float] = (11.0, 35.0),
    params: PreprocessParams = PreprocessParams(),
) -> list[PartialView]:
    """Render ``n`` voxelised visible views of freshly sampled strawberries.

    Each fruit hangs at the origin (random yaw, tilt ≤ 15°); the camera sits ``distance`` away at a
    random azimuth and an elevation in ``elevation_deg`` (positive: camera above, looking down), aimed
    at the fruit centroid with a small random offset so fruit are not always centred. The default
    ranges are those of the shipped scenarios' mast camera (above the fruit, looking down).
    """
    from scipy.spatial.transform import Rotation

    from ..world.fruit import sample_shape

    width, height = image_size
    views: list[PartialView] = []
    while len(views) < n:
        shape = sample_shape(rng)
        tilt = Rotation.from_rotvec(np.r_[rng.normal(0.0, 0.12, 2), 0.0])
        R = (tilt * Rotation.from_euler("z", rng.uniform(0, 2 * np.pi))).as_matrix()
        T_wf = np.eye(4)
        T_wf[:3, :3] = R
        v, f = shape.mesh()
        vw = v @ R.T
        c = R @ shape.centroid()
        az = rng.uniform(0, 2 * np.pi)
        el = np.deg2rad(rng.uniform(*elevation_deg))
        dist = rng.uniform(*distance)
        eye = c + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        T_wc = look_at(eye, c + rng.normal(0.0, 0.01, 3))
        # region of interest: the projected bounding sphere, clipped to the image
        pc = (invert_pose(T_wc) @ np.r_[c, 1.0])[:3]
        uc, vc = K[0, 0] * pc[0] / pc[2] + K[0, 2], K[1, 1] * pc[1] / pc[2] + K[1, 2]
        r_px = K[0, 0] * (shape.bounding_radius() * 1.2) / (pc[2] - shape.bounding_radius())
        roi = (
            max(0, int(uc - r_px)),
            max(0, int(vc - r_px)),
            min(width, int(uc + r_px) + 1),
            min(height, int(vc + r_px) + 1),
        )
        hits = raycast_mesh(vw, f, T_wc, K, roi)
        pts = voxel_downsample(hits, params.voxel_size, params.n_min)
        if len(pts) < params.min_points:
            continue
        views.append(PartialView(pts, (c - eye) / np.linalg.norm(c - eye), shape.max_radius, T_wf, T_wc))
    return views


@dataclass
class OcclusionStats:
    """Removed fractions and centroid shifts per α over a set of views.

    Attributes:
        alphas: (A,) levels.
        removed: (A, V) removed fraction per level and view.
        shift: (A, V) centroid shift of the kept cloud / fruit max radius (NaN if all removed).
    """

    alphas: np.ndarray
    removed: np.ndarray
    shift: np.ndarray
    leaf: LeafModel = field(default_factory=LeafModel)

    def table(self) -> list[dict]:
        """One row per α: measured mean/std [%], paper mean/std [%], mean/max centroid shift [% of radius]."""
        rows = []
        paper = dict(zip(PAPER_ALPHAS, PAPER_REMOVED))
        for i, a in enumerate(self.alphas):
            pm, ps = paper.get(round(float(a), 6), (float("nan"), float("nan")))
            s = self.shift[i][np.isfinite(self.shift[i])]
            rows.append(
                {
                    "alpha": float(a),
                    "removed_mean_pct": 100 * float(self.removed[i].mean()),
                    "removed_std_pct": 100 * float(self.removed[i].std()),
                    "paper_mean_pct": 100 * pm,
                    "paper_std_pct": 100 * ps,
                    "centroid_shift_mean_pct": 100 * float(s.mean()) if len(s) else float("nan"),
                    "centroid_shift_max_pct": 100 * float(s.max()) if len(s) else float("nan"),
                }
            )
        return rows


def _view_arrays(views: list[PartialView]) -> list[np.ndarray]:
    return [v.points_world @ view_frame(v.view_dir) for v in views]


def measure_occlusion(
    views: list[PartialView],
    leaf: LeafModel,
    rng: np.random.Generator,
    alphas: tuple[float, ...] = PAPER_ALPHAS,
) -> OcclusionStats:
    """Apply the leaf model at each α to every view (one side draw per view, shared by all α)."""
    sides = rng.integers(len(SIDES), size=len(views))
    pv = _view_arrays(views)
    removed = np.zeros((len(alphas), len(views)))
    shift = np.full((len(alphas), len(views)), np.nan)
    for j, (p, s, v) in enumerate(zip(pv, sides, views)):
        for i, a in enumerate(alphas):
            m, _ = occlusion_mask(p, a, int(s), leaf)
            removed[i, j] = m.mean()
            shift[i, j] = centroid_shift(p, p[~m], v.max_radius)
    return OcclusionStats(np.asarray(alphas, float), removed, shift, leaf)


def fit_leaf_model(
    views: list[PartialView],
    rng: np.random.Generator,
    d_grid: np.ndarray | None = None,
    t_grid: np.ndarray | None = None,
    alpha_max: float = 0.4,
    std_weight: float = 0.25,
    minimax: bool = False,
) -> tuple[LeafModel, float]:
    """Grid-search ``d`` and ``t_leaf`` minimising the squared error of the mean removed fractions.

    Both the mean and (with weight ``std_weight``) the standard deviation at α = 0.1 … 0.4 enter the loss.

    With ``minimax`` the loss is the largest absolute error instead of the sum of squares.

    Returns:
        ``(best LeafModel, loss)`` (fraction² units, or fraction units with ``minimax``).
    """
    d_grid = np.linspace(0.02, 0.20, 46) if d_grid is None else d_grid
    t_grid = np.linspace(0.004, 0.05, 47) if t_grid is None else t_grid
    sides = rng.integers(len(SIDES), size=len(views))
    pv = _view_arrays(views)
    alphas = np.asarray(PAPER_ALPHAS[1:])
    target_m = np.array([m for m, _ in PAPER_REMOVED[1:]])
    target_s = np.array([s for _, s in PAPER_REMOVED[1:]])
    # per view: normalised coordinates u, v and inward depth, independent of d and t
    comps = []
    for p, s in zip(pv, sides):
        lo, hi = p.min(axis=0), p.max(axis=0)
        c = 0.5 * (lo + hi)
        axis, sign = (0 if s < 2 else 1), (1.0 if s % 2 == 0 else -1.0)
        face = hi[axis] if sign > 0 else lo[axis]
        depth = np.abs(sign * (face - p[:, axis]))
        u = p[:, 1 - axis] - c[1 - axis]
        v = p[:, 2] - c[2]
        comps.append((u, v, depth))
    best = (np.inf, None)
    for d in d_grid:
        # e[i] per view: ellipse radius² at a = alpha*d, b = alpha_max*a
        for t in t_grid:
            fr = np.zeros((len(alphas), len(views)))
            for j, (u, v, depth) in enumerate(comps):
                slab = depth <= t
                q = (u[slab] / d) ** 2 + (v[slab] / (alpha_max * d)) ** 2  # ≤ α² ⇔ inside
                fr[:, j] = (q[None, :] <= (alphas[:, None] ** 2)).sum(axis=1) / len(u)
            err_m = fr.mean(axis=1) - target_m
            err_s = fr.std(axis=1) - target_s
            if minimax:
                loss = float(np.max(np.abs(err_m)) + std_weight * np.max(np.abs(err_s)))
            else:
                loss = float(np.sum(err_m**2) + std_weight * np.sum(err_s**2))
            if loss < best[0]:
                best = (loss, (d, t))
    d, t = best[1]
    log.info("leaf calibration: d=%.4f m, t_leaf=%.4f m, loss=%.5f", d, t, best[0])
    return LeafModel(d=float(d), t_leaf=float(t), alpha_max=alpha_max), best[0]


def scene_partial_views(scenario, n: int, seed: int) -> list[PartialView]:
    """``n`` partial views of fruit as the harvest perceives them: built worlds of ``scenario`` (seeds
    ``seed``, ``seed + 1``, …), settled, perceived without occlusion (simulator masks, the full
    preprocessing chain: median filter, voxel grid, eroded masks, outlier removal)."""
    from ..world import World
    from .pipeline import perceive

    views: list[PartialView] = []
    s = seed
    while len(views) < n:
        world = World.build(scenario, seed=s)
        try:
            world.settle(0.5)
            T_cam = world.camera_spec().T_world_cam
            for obs in perceive(world, np.random.default_rng(s), alpha=0.0):
                if obs.observed and obs.instance_id < len(world.fruits) and len(views) < n:
                    fruit = world.fruits[obs.instance_id]
                    views.append(PartialView(obs.points_world, obs.frontal, fruit.shape.max_radius,
                                             world.fruit_pose(obs.instance_id), T_cam))
        finally:
            world.close()
        s += 1
    return views
