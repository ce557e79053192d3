"""Pinhole RGB-D camera spec and its PyBullet (TinyRenderer) matrices.

``T_world_cam`` uses OpenCV axes: x right, y down, z forward (optical axis). Pixel (u, v) of a point
p_cam is ``u = fx x/z + cx``, ``v = fy y/z + cy``; row 0 is the top of the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import invert_pose

# OpenCV camera axes -> OpenGL camera axes (x right, y up, looking along -z)
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class CameraSpec:
    """An RGB-D camera.

    Attributes:
        width, height: image size [px].
        K: (3,3) intrinsics [px].
        T_world_cam: (4,4) camera pose, OpenCV axes (x right, y down, z forward).
        near, far: clip distances [m] (depth outside is invalid).
        noise: whether perception applies its depth-noise model.
    """

    width: int
    height: int
    K: np.ndarray
    T_world_cam: np.ndarray
    near: float = 0.1
    far: float = 3.0
    noise: bool = False

    def view_matrix(self) -> list[float]:
        """PyBullet view matrix (16 floats, column-major)."""
        T_world_gl = self.T_world_cam @ _CV_TO_GL
        return invert_pose(T_world_gl).T.reshape(-1).tolist()

    def projection_matrix(self) -> list[float]:
        """PyBullet projection matrix from ``K`` (16 floats, column-major), principal point honoured."""
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        w, h, n, f = self.width, self.height, self.near, self.far
        P = np.array(
            [
                [2 * fx / w, 0.0, 1.0 - 2 * cx / w, 0.0],
                [0.0, 2 * fy / h, 2 * cy / h - 1.0, 0.0],
                [0.0, 0.0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0.0, 0.0, -1.0, 0.0],
            ]
        )
        return P.T.reshape(-1).tolist()

    def project(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N,3) world points: returns pixels (N,2) (u, v) and depths (N,) [m] along z."""
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        Tcw = invert_pose(self.T_world_cam)
        pc = pts @ Tcw[:3, :3].T + Tcw[:3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc[:, :2] / z[:, None]) * np.diag(self.K)[:2] + self.K[:2, 2]
        return uv, z


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """OpenCV-axes camera pose (4,4) at ``eye`` looking at ``target`` (world frame), image-up ≈ ``up``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """(3,3) pinhole matrix."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def render(client: int, spec: CameraSpec, segmentation: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render with TinyRenderer.

    Returns:
        rgb (H,W,3) uint8, depth (H,W) float32 metric z-depth [m] (0 where nothing / beyond far),
        seg (H,W) int32 raw PyBullet segmentation (body | (link+1) << 24; −1 background).
    """
    import pybullet as p

    flags = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX if segmentation else p.ER_NO_SEGMENTATION_MASK
    _, _, rgba, zbuf, seg = p.getCameraImage(
        spec.width,
        spec.height,
        viewMatrix=spec.view_matrix(),
        projectionMatrix=spec.projection_matrix(),
        renderer=p.ER_TINY_RENDERER,
        flags=flags,
        physicsClientId=client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(spec.height, spec.width, 4)[:, :, :3]
    zb = np.asarray(zbuf, dtype=np.float64).reshape(spec.height, spec.width)
    n, f = spec.near, spec.far
    depth = (f * n / (f - (f - n) * zb)).astype(np.float32)
    depth[zb >= 1.0 - 1e-7] = 0.0
    seg_arr = np.asarray(seg, dtype=np.int64).reshape(spec.height, spec.width).astype(np.int32)
    return rgb, depth, seg_arr


def seg_body(seg: np.ndarray) -> np.ndarray:
    """Body ids (H,W) from a raw segmentation image (−1 background)."""
    out = np.where(seg < 0, -1, seg & 0xFFFFFF)
    return out.astype(np.int32)
