"""Figures of perception results (matplotlib, Agg backend, written to PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .calibration import PartialView
from .occlusion import PAPER_ALPHAS, SIDES, LeafModel, occlusion_mask, view_frame


def plot_occlusion_examples(
    views: list[PartialView], leaf: LeafModel, rng: np.random.Generator, path: Path, alphas=PAPER_ALPHAS
) -> Path:
    """One row per view, one column per α: kept points (red) and their centroid (blue), in the view frame.

    The view frame is the camera-like frame of :func:`~.occlusion.view_frame` (x right, y down), so the
    panels show the fruit as the camera sees it.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = max(1, len(views))
    fig, axes = plt.subplots(rows, len(alphas), figsize=(2.4 * len(alphas), 2.4 * rows), squeeze=False)
    for i, v in enumerate(views):
        pv = v.points_world @ view_frame(v.view_dir)
        side = int(rng.integers(len(SIDES)))
        for j, a in enumerate(alphas):
            ax = axes[i][j]
            m, _ = occlusion_mask(pv, a, side, leaf)
            kept = pv[~m]
            ax.scatter(pv[m, 0] * 1000, -pv[m, 1] * 1000, s=2, c="0.85")
            ax.scatter(kept[:, 0] * 1000, -kept[:, 1] * 1000, s=3, c="tab:red")
            if len(kept):
                c = kept.mean(axis=0)
                ax.scatter([c[0] * 1000], [-c[1] * 1000], s=40, c="tab:blue", marker="o")
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"α = {a:.1f}")
            ax.set_xlabel(f"{100 * m.mean():.0f} % removed", fontsize=8)
    fig.suptitle("synthetic leaf occlusion (grey: removed, red: kept, blue: centroid)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
