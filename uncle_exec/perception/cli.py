"""``uncle-exec perception …`` commands."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..console import emit, err
from ..errors import UserError

log = logging.getLogger(__name__)


def register(sub) -> None:
    """Add the ``perception`` command group."""
    parser = sub.add_parser("perception", help="RGB-D perception and synthetic leaf occlusion")
    psub = parser.add_subparsers(dest="perception_command", metavar="SUBCOMMAND")
    parser.set_defaults(func=lambda args: parser.print_help())

    cal = psub.add_parser(
        "calibrate-occlusion",
        help="measure removed-point fractions of the leaf model per alpha vs the paper (and optionally refit d, t_leaf)",
    )
    cal.add_argument("scenario", help="scenario name or YAML path (its camera sets distance, angle and intrinsics)")
    cal.add_argument("--views", type=int, default=200, help="number of fruit views (>= 100 recommended)")
    cal.add_argument("--seed", type=int, default=None, help="default: the scenario's seed")
    cal.add_argument("--fit", action="store_true", help="also grid-search d and t_leaf on these views")
    cal.add_argument("--source", choices=("scene", "isolated"), default="scene",
                     help="scene: fruit perceived in built worlds of the scenario, as the harvest sees them (default); "
                          "isolated: single fruit rendered alone at the scenario camera's distance and angle")
    cal.add_argument("--figure", type=Path, default=Path("occlusion_examples.png"), help="PNG of example clouds")
    cal.add_argument("--json", action="store_true", help="print JSON on stdout")
    cal.set_defaults(func=_calibrate)


def _camera_geometry(scenario) -> tuple[np.ndarray, tuple[float, float], tuple[float, float], tuple[int, int]]:
    """K, distance range [m], elevation range [deg] and image size of the scenario's base camera."""
    cam = scenario.camera
    cx = cam.cx if cam.cx is not None else cam.width / 2.0
    cy = cam.cy if cam.cy is not None else cam.height / 2.0
    K = np.array([[cam.fx, 0.0, cx], [0.0, cam.fy, cy], [0.0, 0.0, 1.0]])
    base = np.asarray(scenario.robot.base_position, float)
    eye = base + np.asarray(cam.position_base, float)
    target = base + np.asarray(cam.target_base, float)
    dist = float(np.linalg.norm(target - eye))
    elev = float(np.degrees(np.arcsin((eye[2] - target[2]) / dist)))
    return K, (0.8 * dist, 1.25 * dist), (elev - 12.0, elev + 12.0), (cam.width, cam.height)


def _calibrate(args) -> int:
    from ..world.scenario import load_scenario
    from .calibration import fit_leaf_model, measure_occlusion, sample_partial_views, scene_partial_views
    from .figures import plot_occlusion_examples
    from .occlusion import LeafModel

    if args.views < 1:
        raise UserError(f"--views must be >= 1, got {args.views}")
    scenario = load_scenario(args.scenario)
    seed = scenario.seed if args.seed is None else args.seed
    K, dist, elev, size = _camera_geometry(scenario)
    rng = np.random.default_rng(seed)
    if args.source == "scene":
        err.print(f"perceiving {args.views} fruit views in {scenario.name} worlds (seeds from {seed})")
        views = scene_partial_views(scenario, args.views, seed)
    else:
        err.print(f"rendering {args.views} views ({dist[0]:.2f}-{dist[1]:.2f} m, elevation {elev[0]:.0f}..{elev[1]:.0f} deg)")
        views = sample_partial_views(args.views, rng, K=K, image_size=size, distance=dist, elevation_deg=elev)
    leaf = LeafModel()
    fitted = None
    if args.fit:
        fitted, loss = fit_leaf_model(views, np.random.default_rng(seed + 1))
        err.print(f"fitted d = {fitted.d:.4f} m, t_leaf = {fitted.t_leaf:.4f} m (loss {loss:.5f}); defaults d = {leaf.d}, t_leaf = {leaf.t_leaf}")
    stats = measure_occlusion(views, leaf, np.random.default_rng(seed + 2))
    rows = stats.table()
    fig_path = plot_occlusion_examples(views[:3], leaf, np.random.default_rng(seed + 3), args.figure)
    result = {
        "scenario": scenario.name,
        "views": len(views),
        "source": args.source,
        "mean_points_per_view": float(np.mean([len(v.points_world) for v in views])),
        "leaf": {"d": leaf.d, "t_leaf": leaf.t_leaf, "alpha_max": leaf.alpha_max},
        "fitted": None if fitted is None else {"d": fitted.d, "t_leaf": fitted.t_leaf},
        "levels": rows,
        "figure": str(fig_path),
    }
    columns = ["alpha", "removed %", "± std", "paper %", "± std", "Δ pp", "centroid shift % (mean)", "(max)"]
    table = [
        [
            r["alpha"],
            r["removed_mean_pct"],
            r["removed_std_pct"],
            r["paper_mean_pct"],
            r["paper_std_pct"],
            r["removed_mean_pct"] - r["paper_mean_pct"],
            r["centroid_shift_mean_pct"],
            r["centroid_shift_max_pct"],
        ]
        for r in rows
    ]
    title = f"leaf occlusion, d = {leaf.d} m, t_leaf = {leaf.t_leaf} m, {len(views)} views (shift: % of fruit max radius)"
    emit(result, args.json, title, columns, table)
    if not args.json:
        err.print(f"figure: {fig_path}")
    return 0
