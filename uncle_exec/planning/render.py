"""A picture of a planned pick: overview render, the swept TCP line per segment, the obstacle model."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import ObstacleSpec, transform_points
from ..robot import RobotModel

SEGMENT_COLOURS = {"transit": "#1f77b4", "approach": "#2ca02c", "lift": "#ff7f0e", "retreat": "#9467bd",
                   "place": "#8c564b"}


def _project(points_world: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (NaN behind the camera) of world points (N, 3); OpenCV camera axes."""
    pc = transform_points(np.linalg.inv(T_world_cam), points_world)
    uv = np.full((len(pc), 2), np.nan)
    ok = pc[:, 2] > 1e-3
    uv[ok] = (pc[ok, :2] / pc[ok, 2:3]) @ K[:2, :2].T + K[:2, 2]
    return uv


def _outline_points(spec: ObstacleSpec, n: int = 400, rng: np.random.Generator | None = None) -> np.ndarray:
    """(n, 3) world points on the surface of a fruit obstacle model (sphere / ellipsoid / hull)."""
    rng = rng or np.random.default_rng(0)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    if spec.shape == "sphere":
        local = d * spec.size[0]
    elif spec.shape == "ellipsoid":
        local = d * spec.size[:3]
    elif spec.shape == "hull":
        local = np.asarray(spec.vertices)
    else:
        return np.zeros((0, 3))
    return transform_points(spec.pose, local)


def render_plan(world, robot: RobotModel, segments, obstacles: list[ObstacleSpec], path: Path, title: str = "",
                target_fruit_id: int | None = None) -> Path:
    """Write a PNG: the world's overview camera image with the TCP path of ``segments`` and fruit obstacles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..world.camera import render

    cam = world.overview_camera_spec()
    rgb, _, _ = render(world.client, cam, segmentation=False)
    fig, ax = plt.subplots(figsize=(cam.width / 100, cam.height / 100), dpi=100)
    ax.imshow(rgb)
    for spec in obstacles:
        if spec.kind != "fruit":
            continue
        uv = _project(_outline_points(spec), cam.K, cam.T_world_cam)
        colour = "#ffd700" if spec.fruit_id == target_fruit_id else "#00ffff"
        ax.scatter(uv[:, 0], uv[:, 1], s=1, c=colour, alpha=0.5)
    for seg in segments:
        tcp = np.array([(world.T_world_base @ robot.fk(q))[:3, 3] for q in _dense(seg.q)])
        uv = _project(tcp, cam.K, cam.T_world_cam)
        ax.plot(uv[:, 0], uv[:, 1], "-", lw=2, color=SEGMENT_COLOURS.get(seg.name, "w"), label=seg.name)
    ax.set_xlim(0, cam.width)
    ax.set_ylim(cam.height, 0)
    ax.axis("off")
    ax.legend(loc="lower right", fontsize=7)
    if title:
        ax.set_title(title, fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _dense(q: np.ndarray, step: float = 0.01) -> np.ndarray:
    q = np.atleast_2d(q)
    out = [q[:1]]
    for a, b in zip(q[:-1], q[1:]):
        n = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)
