"""Fruit detectors: image → instance masks.

- :class:`SimulatorDetector`: exact instance masks from the simulator's segmentation and the world's
  body → fruit map (simulation ground truth, stand-in for YOLOv8 + SAM2).
- :class:`ColorDetector`: a ripe-strawberry segmenter on RGB alone (OpenCV HSV threshold, morphology,
  connected components), usable on real camera images.

Both return :class:`Detection` objects; masks are (H,W) bool images aligned with the frame.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from .camera import RGBDFrame

log = logging.getLogger(__name__)


@dataclass
class Detection:
    """One detected fruit instance.

    Attributes:
        instance_id: the world's fruit id (simulator detector, or colour detections matched to one),
            else an arbitrary id ≥ 1000 unique in the frame.
        mask: (H,W) bool.
        score: confidence in [0, 1].
    """

    instance_id: int
    mask: np.ndarray
    score: float


class Detector(Protocol):
    """Anything that turns a frame into detections."""

    def detect(self, frame: RGBDFrame) -> list[Detection]: ...


class SimulatorDetector:
    """Instance masks from the segmentation image.

    Args:
        body_to_fruit: PyBullet body id → fruit id (``World.body_to_fruit``).
        min_pixels: instances with fewer visible pixels are not reported.
    """

    def __init__(self, body_to_fruit: Mapping[int, int], min_pixels: int = 1) -> None:
        self.body_to_fruit = dict(body_to_fruit)
        self.min_pixels = int(min_pixels)

    def detect(self, frame: RGBDFrame) -> list[Detection]:
        """One detection per fruit with ≥ ``min_pixels`` visible pixels, sorted by fruit id."""
        out = []
        for body, fid in sorted(self.body_to_fruit.items(), key=lambda kv: kv[1]):
            mask = frame.seg == body
            if int(mask.sum()) >= self.min_pixels:
                out.append(Detection(int(fid), mask, 1.0))
        return out


@dataclass(frozen=True)
class ColorThresholds:
    """HSV thresholds of ripe-strawberry red (OpenCV ranges: H 0–179, S and V 0–255).

    Attributes:
        hue_low_max: red hues ``[0, hue_low_max]`` …
        hue_high_min: … and ``[hue_high_min, 179]``.
        sat_min, val_min: minimum saturation and value (rejects pink, brown and dark pixels).
        min_area: components smaller than this [px] are dropped.
        open_px, close_px: morphological opening / closing radius [px] (noise, small holes).
    """

    hue_low_max: int = 10
    hue_high_min: int = 165
    sat_min: int = 110
    val_min: int = 60
    min_area: int = 40
    open_px: int = 1
    close_px: int = 1


class ColorDetector:
    """Ripe-strawberry segmenter on RGB: HSV red threshold → open/close → connected components.

    Touching fruit of the same colour merge into one component; the score is the component's mean
    saturation / 255. Works on RGB alone, so it runs on real camera images.
    """

    def __init__(self, thresholds: ColorThresholds = ColorThresholds()) -> None:
        self.t = thresholds

    def red_mask(self, rgb: np.ndarray) -> np.ndarray:
        """(H,W) bool mask of ripe-red pixels of an (H,W,3) uint8 RGB image."""
        img = np.asarray(rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"rgb must be an (H, W, 3) uint8 image, got {img.shape} {img.dtype}")
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
        h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        red = ((h <= self.t.hue_low_max) | (h >= self.t.hue_high_min)) & (s >= self.t.sat_min) & (v >= self.t.val_min)
        m = red.astype(np.uint8)
        if self.t.open_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.t.open_px + 1,) * 2)
            m = cv2.morphologyEx(m, cv2.MORPH_OPEN, k)
        if self.t.close_px > 0:
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * self.t.close_px + 1,) * 2)
            m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, k)
        return m.astype(bool)

    def detect(self, frame: RGBDFrame | np.ndarray) -> list[Detection]:
        """Detections (ids 1000, 1001, … by decreasing area) of an RGBDFrame or a bare RGB image."""
        rgb = frame.rgb if isinstance(frame, RGBDFrame) else frame
        m = self.red_mask(rgb)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
        hsv_s = cv2.cvtColor(np.asarray(rgb), cv2.COLOR_RGB2HSV)[..., 1]
        comps = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= self.t.min_area]
        comps.sort(key=lambda i: (-stats[i, cv2.CC_STAT_AREA], i))
        out = []
        for k, i in enumerate(comps):
            mask = labels == i
            out.append(Detection(1000 + k, mask, float(hsv_s[mask].mean() / 255.0)))
        return out


def match_to_fruit(detections: list[Detection], seg: np.ndarray, body_to_fruit: Mapping[int, int]) -> list[Detection]:
    """Give colour detections the id of the fruit whose body covers most of their mask (simulation only).

    A detection keeps its own id when no fruit covers at least half of it, or when a fruit was already
    claimed by a larger detection.
    """
    claimed: set[int] = set()
    out = []
    for det in detections:
        bodies, counts = np.unique(seg[det.mask], return_counts=True)
        best = int(np.argmax(counts)) if len(counts) else -1
        fid = body_to_fruit.get(int(bodies[best])) if best >= 0 else None
        if fid is not None and counts[best] >= 0.5 * det.mask.sum() and fid not in claimed:
            claimed.add(fid)
            out.append(Detection(int(fid), det.mask, det.score))
        else:
            out.append(det)
    return out


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H,W) bool masks (0.0 when both are empty)."""
    inter = np.logical_and(a, b).sum()
    union = np.logical_or(a, b).sum()
    return float(inter / union) if union else 0.0
