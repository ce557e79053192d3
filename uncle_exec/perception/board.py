"""ChArUco calibration board: its description, printable image, detection and camera pose (PnP).

Board frame (OpenCV's ChArUco convention): origin at the board's top-left outer corner as printed,
x along the squares' columns, y along the rows (down the printed page), z into the board. Lengths in
metres. Detection uses ``cv2.aruco.CharucoDetector`` (OpenCV ≥ 4.7 API, as in the 5.x wheels).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import Field, model_validator

from ..config import StrictModel

log = logging.getLogger(__name__)

_DETECTORS: dict[tuple, tuple] = {}


class BoardSpec(StrictModel):
    """A ChArUco board.

    Attributes:
        squares_x, squares_y: chessboard squares along x (columns) and y (rows).
        square_length: side of one chessboard square [m] (measure the print!).
        marker_length: side of one ArUco marker [m] (< square_length).
        dictionary: OpenCV predefined dictionary name, e.g. ``DICT_5X5_100``.
        min_corners: fewer detected ChArUco corners → the view is not used.
    """

    squares_x: int = Field(7, ge=3, le=40)
    squares_y: int = Field(5, ge=3, le=40)
    square_length: float = Field(0.03, gt=0.0, le=1.0)
    marker_length: float = Field(0.022, gt=0.0, le=1.0)
    dictionary: str = "DICT_5X5_100"
    min_corners: int = Field(8, ge=4)

    @model_validator(mode="after")
    def _check(self) -> BoardSpec:
        if self.marker_length >= self.square_length:
            raise ValueError(f"marker_length ({self.marker_length}) must be below square_length ({self.square_length})")
        if not self.dictionary.startswith("DICT_") or not hasattr(cv2.aruco, self.dictionary):
            raise ValueError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_5X5_100, DICT_4X4_50)")
        return self

    @property
    def size(self) -> tuple[float, float]:
        """Board extent (width along x, height along y) [m]."""
        return self.squares_x * self.square_length, self.squares_y * self.square_length

    def _key(self) -> tuple:
        return (self.squares_x, self.squares_y, self.square_length, self.marker_length, self.dictionary)

    def cv(self) -> tuple[cv2.aruco.CharucoBoard, cv2.aruco.CharucoDetector]:
        """The OpenCV board and a detector for it (cached per board)."""
        key = self._key()
        if key not in _DETECTORS:
            d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
            board = cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length, d)
            _DETECTORS[key] = (board, cv2.aruco.CharucoDetector(board))
        return _DETECTORS[key]

    def image(self, px_per_square: int = 120) -> np.ndarray:
        """Printable (H,W) uint8 image of the board, no margin (pixel (0,0) = board origin)."""
        board, _ = self.cv()
        w, h = self.squares_x * px_per_square, self.squares_y * px_per_square
        return board.generateImage((w, h), marginSize=0, borderBits=1)


@dataclass
class BoardView:
    """The board seen in one image.

    Attributes:
        T_cam_board: (4,4) board pose in the camera frame (OpenCV axes).
        object_points: (n,3) detected corners in the board frame [m].
        image_points: (n,2) their pixels.
        reprojection_rms_px: PnP reprojection error.
    """

    T_cam_board: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray
    reprojection_rms_px: float

    @property
    def n_corners(self) -> int:
        return len(self.object_points)


def project(points: np.ndarray, T_cam_obj: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """Pixels (n,2) of object-frame points (n,3) seen from a camera with pose ``T_cam_obj``."""
    rvec, _ = cv2.Rodrigues(np.asarray(T_cam_obj[:3, :3], float))
    uv, _ = cv2.projectPoints(np.asarray(points, float).reshape(-1, 1, 3), rvec, T_cam_obj[:3, 3].astype(float),
                              np.asarray(K, float), np.zeros(5) if dist is None else np.asarray(dist, float))
    return uv.reshape(-1, 2)


def detect_board(rgb: np.ndarray, K: np.ndarray, board: BoardSpec, dist: np.ndarray | None = None) -> BoardView | str:
    """Find the board in an (H,W,3) uint8 RGB (or (H,W) grey) image and estimate its pose.

    Returns:
        a :class:`BoardView`, or a string saying why there is none (no markers, too few corners,
        collinear corners, PnP failure).
    """
    img = np.asarray(rgb)
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    if gray.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got {gray.dtype}")
    cvb, det = board.cv()
    corners, ids, _, marker_ids = det.detectBoard(gray)
    if corners is None or ids is None or len(ids) == 0:
        n_m = 0 if marker_ids is None else len(marker_ids)
        return f"board not found ({n_m} markers, no ChArUco corners)"
    if len(ids) < board.min_corners:
        return f"too few board corners ({len(ids)} < {board.min_corners})"
    if cvb.checkCharucoCornersCollinear(ids):
        return "board corners are collinear"
    obj, imgp = cvb.matchImagePoints(corners, ids)
    obj, imgp = obj.reshape(-1, 3).astype(float), imgp.reshape(-1, 2).astype(float)
    d = np.zeros(5) if dist is None else np.asarray(dist, float)
    ok, rvec, tvec = cv2.solvePnP(obj, imgp, np.asarray(K, float), d, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return "PnP failed"
    rvec, tvec = cv2.solvePnPRefineLM(obj, imgp, np.asarray(K, float), d, rvec, tvec)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    if T[2, 3] <= 0:
        return "PnP put the board behind the camera"
    err = project(obj, T, K, d) - imgp
    return BoardView(T, obj, imgp, float(np.sqrt(np.mean(np.sum(err**2, axis=1)))))
