"""Synthetic hand–eye calibration views rendered in PyBullet with a known ground truth.

The simulated Z1 harvester (:class:`~uncle_exec.robot.RobotModel`, loaded as a
:class:`~uncle_exec.robot.PyBulletRobot` at the world origin, so world = base frame) moves through
random poses around ``q_ready``; a ChArUco texture on a thin quad is the board.

* eye-in-hand: the camera rides on the flange at ``T_flange_cam`` (truth); the board stands still in
  front of the robot.
* eye-to-hand: the camera stands still at ``T_base_cam`` (truth); the board rides on the flange.

Each accepted view keeps the whole board inside the image and faces the camera within 55°. Flange =
URDF link ``link06`` (the Z1's tool flange). Units: m, rad.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from .. import paths
from ..geometry import invert_pose, make_pose, pose_to_pos_quat
from .board import BoardSpec, BoardView, detect_board
from .camera import RGBDFrame, SimpleCameraSpec, render_frame

log = logging.getLogger(__name__)

Mode = Literal["eye-in-hand", "eye-to-hand"]
FLANGE_LINK = "link06"
#: joint spread [rad] of the random calibration poses around ``q_ready``
POSE_SPREAD = np.array([0.35, 0.25, 0.25, 0.45, 0.35, 0.5])
DEFAULT_K = np.array([[615.0, 0.0, 320.0], [0.0, 615.0, 240.0], [0.0, 0.0, 1.0]])


@dataclass
class SyntheticView:
    """One rendered calibration view: frame, arm joints (6,), flange and TCP poses in the base frame."""

    frame: RGBDFrame
    q: np.ndarray
    T_base_flange: np.ndarray
    T_base_tcp: np.ndarray
    detection: BoardView


@dataclass
class SyntheticHandEye:
    """Views plus the ground truth.

    Attributes:
        mode: which set-up was rendered.
        T_true: (4,4) ``T_flange_cam`` (eye-in-hand) or ``T_base_cam`` (eye-to-hand).
        T_board: (4,4) ``T_base_board`` (eye-in-hand) or ``T_flange_board`` (eye-to-hand).
        views: accepted views; rejected: number of sampled poses that were not usable.
    """

    mode: Mode
    T_true: np.ndarray
    T_board: np.ndarray
    views: list[SyntheticView] = field(default_factory=list)
    rejected: int = 0


def _board_texture(board: BoardSpec) -> Path:
    """PNG of the board in the cache folder (content-addressed, written atomically)."""
    img = board.image(px_per_square=120)
    # OpenGL texture rows run bottom-up: the quad's uv below flips v so the print is not mirrored
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise RuntimeError("could not encode the board texture")
    data = buf.tobytes()
    out = paths.cache_dir() / f"charuco_{hashlib.sha1(data).hexdigest()[:12]}.png"
    if not out.is_file():
        fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".png.tmp")
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, out)
    return out


def _create_board(client: int, board: BoardSpec) -> int:
    """A textured quad whose body frame is the board frame (printed face towards −z)."""
    import pybullet as p

    w, h = board.size
    verts = [[0.0, 0.0, 0.0], [w, 0.0, 0.0], [w, h, 0.0], [0.0, h, 0.0]]
    uvs = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]
    vis = p.createVisualShape(
        p.GEOM_MESH, vertices=verts, indices=[0, 2, 1, 0, 3, 2], uvs=uvs, normals=[[0.0, 0.0, -1.0]] * 4,
        rgbaColor=[1, 1, 1, 1], physicsClientId=client,
    )
    body = p.createMultiBody(0.0, -1, vis, physicsClientId=client)
    tex = p.loadTexture(str(_board_texture(board)), physicsClientId=client)
    p.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
    return body


def default_truth(mode: Mode, robot) -> tuple[np.ndarray, np.ndarray]:
    """Ground truth (T_true, T_board) of the synthetic set-up, see :class:`SyntheticHandEye`.

    Eye-in-hand: camera 6 cm beside and 8 cm behind the TCP, tilted (6°, −4°, 3°), board 0.38 m ahead of
    it at ``q_ready``. Eye-to-hand: board 5 cm in front of the jaws, turned 10°; camera 0.5 m ahead of
    the ready TCP looking back at it.
    """
    from ..world.camera import look_at

    q = robot.q_ready
    T_base_flange = robot.fk_frames(q)[FLANGE_LINK]
    T_base_tcp = robot.fk(q)
    T_flange_tcp = invert_pose(T_base_flange) @ T_base_tcp
    if mode == "eye-in-hand":
        R = Rotation.from_euler("xyz", [6.0, -4.0, 3.0], degrees=True).as_quat()
        T_flange_cam = T_flange_tcp @ make_pose([0.0, -0.06, -0.08], R)
        T_base_cam = T_base_flange @ T_flange_cam
        centre = T_base_cam[:3, 3] + 0.38 * T_base_cam[:3, 2]
        T_base_board = np.eye(4)
        T_base_board[:3, :3] = T_base_cam[:3, :3]
        return T_flange_cam, _centred(T_base_board, centre, BoardSpec())
    R_tcp_board = np.diag([1.0, -1.0, -1.0]) @ Rotation.from_euler("z", 10.0, degrees=True).as_matrix()
    T_tcp_board = np.eye(4)
    T_tcp_board[:3, :3] = R_tcp_board
    T_flange_board = T_flange_tcp @ _centred(T_tcp_board, np.array([0.0, 0.0, 0.05]), BoardSpec())
    p_tcp = T_base_tcp[:3, 3]
    T_base_cam = look_at(p_tcp + np.array([0.48, 0.12, 0.10]), p_tcp)
    return T_base_cam, T_flange_board


def _centred(T: np.ndarray, centre: np.ndarray, board: BoardSpec) -> np.ndarray:
    """``T`` with its origin moved so that the board's centre lies at ``centre`` (parent frame)."""
    w, h = board.size
    out = T.copy()
    out[:3, 3] = centre - T[:3, :3] @ np.array([w / 2, h / 2, 0.0])
    return out


def _in_view(T_cam_board: np.ndarray, board: BoardSpec, K: np.ndarray, size: tuple[int, int], margin: float = 15.0) -> bool:
    w, h = board.size
    pc = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], float) @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    if np.any(pc[:, 2] < 0.15) or np.any(pc[:, 2] > 1.2):
        return False
    uv = pc[:, :2] / pc[:, 2:] * np.diag(K)[:2] + K[:2, 2]
    W, H = size
    if np.any(uv < margin) or np.any(uv[:, 0] > W - margin) or np.any(uv[:, 1] > H - margin):
        return False
    return float(T_cam_board[2, 2]) > np.cos(np.radians(55.0))  # board z (into it) vs optical axis


def render_handeye_views(
    n_views: int,
    mode: Mode = "eye-in-hand",
    board: BoardSpec | None = None,
    seed: int = 0,
    K: np.ndarray | None = None,
    size: tuple[int, int] = (640, 480),
    truth: tuple[np.ndarray, np.ndarray] | None = None,
    max_tries: int | None = None,
) -> SyntheticHandEye:
    """Render ``n_views`` usable calibration views of the simulated Z1 and a ChArUco board.

    Args:
        n_views: views wanted (≥ 3).
        mode: "eye-in-hand" or "eye-to-hand".
        board: the board (default :class:`BoardSpec`; the default truth is laid out for it).
        seed: pose sampling seed (same seed ⇒ same views).
        K: (3,3) intrinsics (default D435i-like 615 px at 640×480); size: (width, height) [px].
        truth: override of (T_true, T_board), see :class:`SyntheticHandEye`.
        max_tries: sampled poses before giving up (default 40 × n_views).

    Raises:
        RuntimeError: fewer than ``n_views`` usable poses within ``max_tries``.
    """
    import pybullet as p

    from ..robot import RobotModel

    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"mode must be 'eye-in-hand' or 'eye-to-hand', got {mode!r}")
    if n_views < 3:
        raise ValueError(f"n_views must be >= 3, got {n_views}")
    board = board or BoardSpec()
    K = DEFAULT_K.copy() if K is None else np.asarray(K, float)
    robot = RobotModel.load()
    T_true, T_board = truth if truth is not None else default_truth(mode, robot)
    out = SyntheticHandEye(mode, np.asarray(T_true, float), np.asarray(T_board, float))
    rng = np.random.default_rng(seed)
    lo, hi = robot.limits.lower, robot.limits.upper
    cid = p.connect(p.DIRECT)
    try:
        arm = robot.load_pybullet(cid, np.eye(4), visual=False)
        body = _create_board(cid, board)
        if mode == "eye-in-hand":
            pos, quat = pose_to_pos_quat(T_board)
            p.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(), physicsClientId=cid)
        tries = 0
        limit = max_tries or 40 * n_views
        while len(out.views) < n_views:
            if tries >= limit:
                raise RuntimeError(f"only {len(out.views)} of {n_views} usable calibration views in {limit} tries")
            tries += 1
            q = np.clip(robot.q_ready + rng.uniform(-1.0, 1.0, 6) * POSE_SPREAD, lo, hi)
            if robot.self_collision(q):
                out.rejected += 1
                continue
            T_base_flange = robot.fk_frames(q)[FLANGE_LINK]
            if mode == "eye-in-hand":
                T_base_cam, T_base_board = T_base_flange @ T_true, T_board
            else:
                T_base_cam, T_base_board = T_true, T_base_flange @ T_board
            if not _in_view(invert_pose(T_base_cam) @ T_base_board, board, K, size):
                out.rejected += 1
                continue
            arm.set_q(q)
            if mode == "eye-to-hand":
                pos, quat = pose_to_pos_quat(T_base_board)
                p.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(), physicsClientId=cid)
            frame = render_frame(cid, SimpleCameraSpec(size[0], size[1], K, T_base_cam, near=0.05, far=3.0))
            det = detect_board(frame.rgb, K, board)
            if isinstance(det, str):
                log.debug("synthetic view rejected: %s", det)
                out.rejected += 1
                continue
            out.views.append(SyntheticView(frame, q, T_base_flange, robot.fk(q), det))
    finally:
        p.disconnect(physicsClientId=cid)
    log.info("rendered %d %s views (%d poses rejected)", len(out.views), mode, out.rejected)
    return out
