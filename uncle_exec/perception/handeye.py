"""Hand–eye calibration of the RGB-D camera from ChArUco board views (OpenCV), saved as YAML.

Two set-ups:

* **eye-in-hand** — camera on the arm; solves ``T_flange_cam`` (flange = ``link06``) from views of a
  board that stands still. The camera's world pose at joints q is
  ``T_world_base · T_base_flange(q) · T_flange_cam``; the result also stores ``T_tcp_cam``.
* **eye-to-hand** — camera fixed; solves ``T_base_cam`` from views of a board held by the arm.

Solvers: ``cv2.calibrateHandEye`` (tsai, park, horaud, andreff, daniilidis) and
``cv2.calibrateRobotWorldHandEye`` (shah, li); ``method="auto"`` runs them all and keeps the one with
the smallest corner reprojection error of the whole chain, then :func:`refine` polishes it by least
squares on every detected corner (on synthetic views: closed form ≈ 3–5 mm / 0.6°, refined ≈ 0.1–0.4 mm /
0.05–0.1°). Residuals: the board's pose implied by
each view (in the base frame for eye-in-hand, in the flange frame for eye-to-hand) scatters around
its consensus by ``translation_rms_mm`` / ``rotation_rms_deg``; ``reprojection_rms_px`` re-projects
every detected corner through the calibrated chain.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from pydantic import Field, field_validator
from scipy.spatial.transform import Rotation

from ..config import StrictModel, load_yaml
from ..errors import UserError
from ..geometry import invert_pose
from .board import BoardSpec, BoardView, detect_board, project

log = logging.getLogger(__name__)

Mode = Literal["eye-in-hand", "eye-to-hand"]
FLANGE_LINK = "link06"
HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
METHODS = (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS)
MIN_ROTATION_SPREAD_DEG = 5.0

Matrix4 = list[list[float]]


def _check_pose(v: Matrix4 | None) -> Matrix4 | None:
    if v is None:
        return v
    T = np.asarray(v, float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError("must be a finite 4x4 matrix")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-4 or abs(np.linalg.det(R) - 1) > 1e-4 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError("must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return v


class Residuals(StrictModel):
    """Calibration residuals (see module docstring)."""

    translation_rms_mm: float
    translation_max_mm: float
    rotation_rms_deg: float
    rotation_max_deg: float
    reprojection_rms_px: float


class HandEyeResult(StrictModel):
    """What ``handeye.yaml`` holds. Poses are 4×4 row-major lists, metres.

    Attributes:
        mode: "eye-in-hand" (``T_flange_cam`` and ``T_tcp_cam`` set) or "eye-to-hand" (``T_base_cam`` set).
        method: the solver kept; flange_frame: URDF link of the flange (``link06``).
        n_views: views in the recording; n_used: views with a detected board.
        residuals: of the kept method; methods: residuals of every method tried.
        skipped: "frame_007.npz: board not found (…)" for each unused view.
    """

    mode: Mode
    method: str
    flange_frame: str = FLANGE_LINK
    T_flange_cam: Matrix4 | None = None
    T_tcp_cam: Matrix4 | None = None
    T_base_cam: Matrix4 | None = None
    n_views: int = Field(ge=0)
    n_used: int = Field(ge=0)
    residuals: Residuals
    methods: dict[str, Residuals] = {}
    board: BoardSpec = BoardSpec()
    skipped: list[str] = []

    @field_validator("T_flange_cam", "T_tcp_cam", "T_base_cam")
    @classmethod
    def _rigid(cls, v: Matrix4 | None) -> Matrix4 | None:
        return _check_pose(v)

    def transform(self) -> np.ndarray:
        """The calibrated (4,4): ``T_flange_cam`` (eye-in-hand) or ``T_base_cam`` (eye-to-hand)."""
        T = self.T_flange_cam if self.mode == "eye-in-hand" else self.T_base_cam
        if T is None:
            raise UserError(f"hand-eye result ({self.mode}) lacks its {'T_flange_cam' if self.mode == 'eye-in-hand' else 'T_base_cam'}")
        return np.asarray(T, float)

    def camera_pose_world(self, q: np.ndarray, robot, T_world_base: np.ndarray) -> np.ndarray:
        """Camera pose ``T_world_cam`` (4,4) at arm joints ``q`` (6,) for a ``RobotModel`` on ``T_world_base``."""
        if self.mode == "eye-to-hand":
            return np.asarray(T_world_base, float) @ self.transform()
        return np.asarray(T_world_base, float) @ robot.fk_frames(q)[self.flange_frame] @ self.transform()


def save_handeye(result: HandEyeResult, path: str | Path) -> Path:
    """Write ``result`` as YAML (atomically) and return the path."""
    import os
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = "# hand-eye calibration (uncle-exec calibrate hand-eye); poses are 4x4, metres\n"
    text += yaml.safe_dump(result.model_dump(), sort_keys=False, default_flow_style=None, width=200)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".yaml.tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
    return path


def load_handeye(path: str | Path) -> HandEyeResult:
    """Read a hand–eye YAML. Raises :class:`~uncle_exec.errors.ConfigError` naming the bad key."""
    return load_yaml(path, HandEyeResult)


# ---------------------------------------------------------------------------------------- solving
@dataclass
class CalibrationView:
    """One usable view: the flange pose ``T_base_flange`` (4,4), the board detection, intrinsics (3,3), distortion (5,)."""

    T_base_flange: np.ndarray
    detection: BoardView
    K: np.ndarray
    dist: np.ndarray
    name: str = ""


def _split(Ts: list[np.ndarray]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    return [T[:3, :3].copy() for T in Ts], [T[:3, 3].reshape(3, 1).copy() for T in Ts]


def _join(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, float)
    T[:3, 3] = np.asarray(t, float).ravel()
    return T


def _solve(views: list[CalibrationView], mode: Mode, method: str) -> np.ndarray:
    A = [v.T_base_flange for v in views]
    B = [v.detection.T_cam_board for v in views]
    if method in HAND_EYE_METHODS:
        g2b = A if mode == "eye-in-hand" else [invert_pose(T) for T in A]
        Rg, tg = _split(g2b)
        Rt, tt = _split(B)
        R, t = cv2.calibrateHandEye(Rg, tg, Rt, tt, method=HAND_EYE_METHODS[method])
        return _join(R, t)
    b2g = [invert_pose(T) for T in A]  # T_flange_base
    w2c = B if mode == "eye-in-hand" else [invert_pose(T) for T in B]
    Rw, tw = _split(w2c)
    Rb, tb = _split(b2g)
    R_b2w, t_b2w, R_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(Rw, tw, Rb, tb, method=ROBOT_WORLD_METHODS[method])
    if mode == "eye-in-hand":
        return invert_pose(_join(R_g2c, t_g2c))  # T_flange_cam
    return invert_pose(_join(R_b2w, t_b2w))  # T_base_cam


def _chain(views: list[CalibrationView], mode: Mode, X: np.ndarray) -> list[np.ndarray]:
    """The board pose each view implies: T_base_board (eye-in-hand) or T_flange_board (eye-to-hand)."""
    if mode == "eye-in-hand":
        return [v.T_base_flange @ X @ v.detection.T_cam_board for v in views]
    return [invert_pose(v.T_base_flange) @ X @ v.detection.T_cam_board for v in views]


def residuals(views: list[CalibrationView], mode: Mode, X: np.ndarray) -> tuple[Residuals, np.ndarray]:
    """Residuals of transform ``X`` over ``views`` and the consensus board pose (4,4)."""
    C = _chain(views, mode, X)
    pos = np.array([T[:3, 3] for T in C])
    rots = Rotation.from_matrix(np.array([T[:3, :3] for T in C]))
    mean = _join(rots.mean().as_matrix(), pos.mean(axis=0))
    dt = np.linalg.norm(pos - mean[:3, 3], axis=1) * 1000.0
    dr = np.degrees((rots * Rotation.from_matrix(mean[:3, :3]).inv()).magnitude())
    errs = []
    for v in views:
        d = v.detection
        errs.append(project(d.object_points, _predicted(v, mode, X, mean), v.K, v.dist) - d.image_points)
    e = np.concatenate(errs)
    res = Residuals(
        translation_rms_mm=float(np.sqrt(np.mean(dt**2))),
        translation_max_mm=float(dt.max()),
        rotation_rms_deg=float(np.sqrt(np.mean(dr**2))),
        rotation_max_deg=float(dr.max()),
        reprojection_rms_px=float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
    )
    return res, mean


def _predicted(v: CalibrationView, mode: Mode, X: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Board pose in the camera predicted by the chain (4,4)."""
    if mode == "eye-in-hand":
        return invert_pose(X) @ invert_pose(v.T_base_flange) @ C
    return invert_pose(X) @ v.T_base_flange @ C


def _perturb(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``T`` moved by a 6-vector (rotation vector [rad], translation [m]), applied on the left."""
    D = _join(Rotation.from_rotvec(x[:3]).as_matrix(), x[3:])
    out = T.copy()
    out[:3, :3] = D[:3, :3] @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + x[3:]
    return out


def refine(views: list[CalibrationView], mode: Mode, X0: np.ndarray) -> np.ndarray:
    """Jointly refine ``X`` and the board pose by least squares on every corner's reprojection error [px].

    The closed-form solvers weigh rotations and translations by their own algebra; this step makes
    the estimate the maximum-likelihood one under pixel noise (scipy ``least_squares``, Huber loss
    at 1 px so a badly detected corner cannot pull the result).
    """
    from scipy.optimize import least_squares

    _, C0 = residuals(views, mode, X0)

    def fun(x: np.ndarray) -> np.ndarray:
        X, C = _perturb(X0, x[:6]), _perturb(C0, x[6:])
        return np.concatenate([
            (project(v.detection.object_points, _predicted(v, mode, X, C), v.K, v.dist) - v.detection.image_points).ravel()
            for v in views
        ])

    sol = least_squares(fun, np.zeros(12), loss="huber", f_scale=1.0, x_scale=np.tile([0.01, 0.01, 0.01, 0.005, 0.005, 0.005], 2))
    return _perturb(X0, sol.x[:6])


def rotation_spread_deg(T_base_flange: list[np.ndarray]) -> float:
    """Largest relative rotation [deg] between any two flange poses."""
    R = Rotation.from_matrix(np.array([T[:3, :3] for T in T_base_flange]))
    return float(max(np.degrees((R[i].inv() * R).magnitude()).max() for i in range(len(R))))


def calibrate_views(
    views: list[CalibrationView],
    mode: Mode = "eye-in-hand",
    method: str = "auto",
    flange_to_tcp: np.ndarray | None = None,
    board: BoardSpec | None = None,
    n_views: int | None = None,
    skipped: list[str] | None = None,
    refine_result: bool = True,
) -> HandEyeResult:
    """Solve the hand–eye transform from usable views.

    Args:
        views: ≥ 3 views with clearly different flange orientations (≥ 5° apart).
        mode: "eye-in-hand" → ``T_flange_cam``; "eye-to-hand" → ``T_base_cam``.
        method: one of :data:`METHODS` or "auto" (all; smallest reprojection error wins).
        flange_to_tcp: (4,4) ``T_flange_tcp`` to also store ``T_tcp_cam`` (eye-in-hand).
        board, n_views, skipped: recorded in the result.
        refine_result: polish the kept solution with :func:`refine` (method name gets "+refine").

    Raises:
        UserError: too few views, poses too alike, unknown method or mode, or no solver succeeded.
    """
    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise UserError(f"unknown hand-eye mode {mode!r}; expected eye-in-hand or eye-to-hand")
    if method != "auto" and method not in METHODS:
        raise UserError(f"unknown hand-eye method {method!r}; expected auto or one of {', '.join(METHODS)}")
    if len(views) < 3:
        raise UserError(f"hand-eye calibration needs at least 3 views with the board detected, got {len(views)} (10-20 recommended)")
    spread = rotation_spread_deg([v.T_base_flange for v in views])
    if spread < MIN_ROTATION_SPREAD_DEG:
        raise UserError(f"the arm poses are too alike (largest rotation between them {spread:.1f} deg < "
                        f"{MIN_ROTATION_SPREAD_DEG} deg): tilt the wrist about different axes between views")
    tried: dict[str, tuple[np.ndarray, Residuals]] = {}
    for name in (METHODS if method == "auto" else (method,)):
        try:
            X = _solve(views, mode, name)
        except cv2.error as exc:
            log.warning("hand-eye method %s failed: %s", name, exc)
            continue
        if not np.all(np.isfinite(X)) or abs(np.linalg.det(X[:3, :3]) - 1.0) > 1e-3:
            log.warning("hand-eye method %s returned a degenerate transform", name)
            continue
        tried[name] = (X, residuals(views, mode, X)[0])
    if not tried:
        raise UserError("no hand-eye solver produced a valid transform from these views")
    best = min(tried, key=lambda k: tried[k][1].reprojection_rms_px)
    X, res = tried[best]
    if refine_result:
        Xr = refine(views, mode, X)
        rr = residuals(views, mode, Xr)[0]
        if rr.reprojection_rms_px <= res.reprojection_rms_px:
            X, res, best = Xr, rr, f"{best}+refine"
            tried[best] = (X, res)
    log.info("hand-eye %s: method %s, reprojection %.3f px, %.2f mm / %.3f deg", mode, best,
             res.reprojection_rms_px, res.translation_rms_mm, res.rotation_rms_deg)
    T_tcp_cam = None
    if mode == "eye-in-hand" and flange_to_tcp is not None:
        T_tcp_cam = (invert_pose(np.asarray(flange_to_tcp, float)) @ X).tolist()
    return HandEyeResult(
        mode=mode,
        method=best,
        T_flange_cam=X.tolist() if mode == "eye-in-hand" else None,
        T_tcp_cam=T_tcp_cam,
        T_base_cam=X.tolist() if mode == "eye-to-hand" else None,
        n_views=len(views) if n_views is None else int(n_views),
        n_used=len(views),
        residuals=res,
        methods={k: v[1] for k, v in tried.items()},
        board=board or BoardSpec(),
        skipped=list(skipped or []),
    )


def calibrate_recording(
    path: str | Path, mode: Mode = "eye-in-hand", method: str = "auto", board: BoardSpec | None = None,
    refine_result: bool = True,
) -> HandEyeResult:
    """Calibrate from a folder recorded by :class:`~.sources.FrameRecorder`.

    Each frame needs the arm pose: ``T_base_flange`` (4,4), or ``q`` (6,) from which the Z1 model's
    forward kinematics gives it. The board comes from ``board`` or the recording's ``metadata.board``.
    Distortion: the frame's ``dist`` when stored, else none.

    Raises:
        UserError: unreadable recording, frames without an arm pose, too few usable views.
    """
    from ..robot import RobotModel
    from .sources import RecordedSource

    src = RecordedSource(path)
    if board is None:
        meta_board = src.metadata.get("board")
        try:
            board = BoardSpec(**meta_board) if isinstance(meta_board, dict) else BoardSpec()
        except ValueError as exc:
            raise UserError(f"{path}: bad board description in index.json metadata: {exc}") from None
    robot = RobotModel.load()
    views: list[CalibrationView] = []
    skipped: list[str] = []
    for rec in src:
        name = str(rec.info.get("file"))
        if "T_base_flange" in rec.extras:
            T_bf = np.asarray(rec.extras["T_base_flange"], float)
        elif "q" in rec.extras:
            T_bf = robot.fk_frames(rec.extras["q"])[FLANGE_LINK]
        else:
            raise UserError(f"{path}/{name}: no arm pose stored (needs T_base_flange or q); record with the arm attached")
        dist = np.asarray(rec.extras.get("dist", np.zeros(5)), float)
        det = detect_board(rec.frame.rgb, rec.frame.K, board, dist)
        if isinstance(det, str):
            skipped.append(f"{name}: {det}")
            continue
        views.append(CalibrationView(T_bf, det, rec.frame.K, dist, name))
    q = robot.q_ready
    T_flange_tcp = invert_pose(robot.fk_frames(q)[FLANGE_LINK]) @ robot.fk(q)
    return calibrate_views(views, mode, method, T_flange_tcp, board, n_views=len(src), skipped=skipped,
                           refine_result=refine_result)


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error [m], rotation error [deg]) between two poses."""
    E = invert_pose(np.asarray(T_true, float)) @ np.asarray(T_est, float)
    return float(np.linalg.norm(E[:3, 3])), float(np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()))
