"""Perception stage: RGB-D frame → per-fruit partial point clouds, detectors, synthetic leaf occlusion.

Public API (see docs/interfaces.md): :func:`render_frame`, :class:`RGBDFrame`, :class:`Detection`,
:class:`FruitObservation`, :func:`apply_leaf_occlusion`, :class:`LeafModel`, :class:`OcclusionResult`,
:func:`perceive`; camera sources (:class:`SimCameraSource`, :class:`RealSenseSource`,
:class:`RecordedSource`, :class:`FrameRecorder`) and the hand–eye result (:func:`load_handeye`).
"""

from .camera import RGBDFrame, render_frame
from .detectors import ColorDetector, Detection, SimulatorDetector
from .occlusion import LeafModel, OcclusionResult, apply_leaf_occlusion
from .pipeline import FruitObservation, observe_instances, perceive
from .handeye import HandEyeResult, load_handeye
from .preprocess import PreprocessParams
from .sources import CameraSource, FrameRecorder, RealSenseSource, RecordedSource, SimCameraSource, open_source

__all__ = [
    "CameraSource",
    "FrameRecorder",
    "HandEyeResult",
    "RealSenseSource",
    "RecordedSource",
    "SimCameraSource",
    "load_handeye",
    "open_source",
    "ColorDetector",
    "Detection",
    "FruitObservation",
    "LeafModel",
    "OcclusionResult",
    "PreprocessParams",
    "RGBDFrame",
    "SimulatorDetector",
    "apply_leaf_occlusion",
    "observe_instances",
    "perceive",
    "render_frame",
]
