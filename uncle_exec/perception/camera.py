"""RGB-D rendering from PyBullet with pinhole intrinsics and an optional D435i-like depth-noise model.

Camera frame: OpenCV axes (x right, y down, z forward). ``T_world_cam`` (4,4) maps camera-frame
points into the world. PyBullet (OpenGL) looks along −z with y up, so the view matrix is the inverse
of ``T_world_cam · diag(1, −1, −1, 1)``; the projection matrix is built from K so that a point projects
to the same pixel as ``u = fx·x/z + cx`` with integer pixel centres (OpenCV convention).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from ..world.camera import CameraSpec

log = logging.getLogger(__name__)

_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


class CameraSpecLike(Protocol):
    """What :func:`render_frame` needs from a camera spec (``uncle_exec.world`` ``CameraSpec``)."""

    width: int
    height: int
    K: np.ndarray
    T_world_cam: np.ndarray
    near: float
    far: float
    noise: bool


SimpleCameraSpec = CameraSpec
"""A stand-alone camera spec: the world's :class:`~uncle_exec.world.camera.CameraSpec` (same fields and units)."""


@dataclass
class RGBDFrame:
    """One aligned RGB-D frame.

    Attributes:
        rgb: (H,W,3) uint8.
        depth: (H,W) float32 metric depth along the optical axis [m], 0 = invalid.
        seg: (H,W) int32 PyBullet body id per pixel, −1 where nothing was hit.
        K: (3,3) intrinsics.
        T_world_cam: (4,4) camera pose, OpenCV axes.
    """

    rgb: np.ndarray
    depth: np.ndarray
    seg: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W)."""
        return self.depth.shape  # type: ignore[return-value]


@dataclass(frozen=True)
class DepthNoise:
    """D435i-like depth noise (applied to metric depth).

    Attributes:
        sigma_rel: depth standard deviation as a fraction of depth (0.75 %).
        quantum: depth quantisation step [m] (D435i depth unit 1 mm).
        edge_jump: a pixel whose 3×3 neighbourhood spans more than this depth range [m] is an edge.
        edge_dropout: probability that an edge pixel becomes invalid.
        dropout: probability that any other valid pixel becomes invalid.
    """

    sigma_rel: float = 0.0075
    quantum: float = 0.001
    edge_jump: float = 0.02
    edge_dropout: float = 0.5
    dropout: float = 0.002


def view_matrix(T_world_cam: np.ndarray) -> list[float]:
    """PyBullet view matrix (16 floats, column-major) for an OpenCV-axes camera pose."""
    T_world_gl = np.asarray(T_world_cam, float) @ _GL_FROM_CV
    return list(np.linalg.inv(T_world_gl).flatten(order="F"))


def projection_matrix(K: np.ndarray, width: int, height: int, near: float, far: float) -> list[float]:
    """PyBullet (OpenGL) projection matrix (16 floats, column-major) equivalent to intrinsics K.

    OpenGL pixel centres sit at half-integers; shifting the principal point by 0.5 px makes integer
    pixel indices the centres, as in OpenCV.
    """
    fx, fy = K[0, 0], K[1, 1]
    cx, cy = K[0, 2] + 0.5, K[1, 2] + 0.5
    P = np.array(
        [
            [2 * fx / width, 0.0, 1.0 - 2 * cx / width, 0.0],
            [0.0, 2 * fy / height, 2 * cy / height - 1.0, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return list(P.flatten(order="F"))


def zbuffer_to_depth(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL z-buffer values in [0, 1] → metric depth along the optical axis [m]."""
    z = np.asarray(zbuf, dtype=np.float64)
    return far * near / (far - (far - near) * z)


def add_depth_noise(depth: np.ndarray, rng: np.random.Generator, noise: DepthNoise = DepthNoise()) -> np.ndarray:
    """Apply :class:`DepthNoise` to a (H,W) metric depth image (0 = invalid stays invalid)."""
    d = np.asarray(depth, dtype=np.float64)
    valid = d > 0
    kernel = np.ones((3, 3), np.uint8)
    d32 = np.where(valid, d, 0.0).astype(np.float32)
    big = np.where(valid, d, 1e3).astype(np.float32)
    span = cv2.dilate(d32, kernel) - cv2.erode(big, kernel)
    edge = valid & (span > noise.edge_jump)
    noisy = d + rng.normal(0.0, 1.0, d.shape) * noise.sigma_rel * d
    noisy = np.round(noisy / noise.quantum) * noise.quantum
    u = rng.random(d.shape)
    drop = np.where(edge, u < noise.edge_dropout, u < noise.dropout)
    out = np.where(valid & ~drop & (noisy > 0), noisy, 0.0)
    return out.astype(np.float32)


def render_frame(
    client: int,
    spec: CameraSpecLike,
    rng: np.random.Generator | None = None,
    noise: DepthNoise = DepthNoise(),
) -> RGBDFrame:
    """Render RGB, metric depth and body-id segmentation of the PyBullet world ``client``.

    Args:
        client: PyBullet physics client id.
        spec: camera (size, K, OpenCV pose, clip planes, ``noise`` switch).
        rng: required when ``spec.noise`` is True (draws the depth noise).
        noise: noise parameters.

    Raises:
        ValueError: noise requested without ``rng``, or a bad spec.
    """
    import pybullet as p

    w, h = int(spec.width), int(spec.height)
    K = np.asarray(spec.K, dtype=float)
    if K.shape != (3, 3) or w <= 0 or h <= 0 or not (0 < spec.near < spec.far):
        raise ValueError(f"bad camera spec: K {K.shape}, size {w}x{h}, near {spec.near}, far {spec.far}")
    if spec.noise and rng is None:
        raise ValueError("depth noise is on: render_frame needs an rng")
    _, _, rgba, zbuf, seg = p.getCameraImage(
        w,
        h,
        viewMatrix=view_matrix(spec.T_world_cam),
        projectionMatrix=projection_matrix(K, w, h, spec.near, spec.far),
        renderer=p.ER_TINY_RENDERER,
        shadow=0,
        lightDirection=[0.3, -0.4, 1.0],
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    seg = np.asarray(seg, dtype=np.int64).reshape(h, w)
    seg = np.where(seg < 0, -1, seg & 0xFFFFFF).astype(np.int32)
    depth = zbuffer_to_depth(np.asarray(zbuf, dtype=np.float64).reshape(h, w), spec.near, spec.far)
    depth = np.where((seg >= 0) & (depth < spec.far * 0.999), depth, 0.0).astype(np.float32)
    if spec.noise:
        depth = add_depth_noise(depth, rng, noise)  # type: ignore[arg-type]
    return RGBDFrame(rgb=rgb, depth=depth, seg=seg, K=K.copy(), T_world_cam=np.asarray(spec.T_world_cam, float).copy())
