"""calibration package of casco-robot: ChArUco detection, intrinsics, hand-eye calibration, extrinsics files.

Perception reads the result with ``load_extrinsics(path) -> Extrinsics``.
"""

from calibration.board import BoardDetection, BoardDetector, BoardPose, CharucoBoardSpec
from calibration.calibrate import CalibrationOptions, CalibrationResult, calibrate_views
from calibration.capture import CalibrationBackend, CalibrationCamera, capture_and_calibrate, capture_views
from calibration.errors import CalibrationError, CalibrationFormatError
from calibration.extrinsics import Extrinsics, load_extrinsics, save_extrinsics
from calibration.handeye import METHODS, SETUPS, HandEyeOptions, HandEyeResult, calibrate_hand_eye
from calibration.intrinsics import Intrinsics, calibrate_intrinsics
from calibration.views import CapturedView, ViewSet, load_views, save_views

__all__ = [
    "BoardDetection", "BoardDetector", "BoardPose", "CharucoBoardSpec",
    "CalibrationOptions", "CalibrationResult", "calibrate_views",
    "CalibrationBackend", "CalibrationCamera", "capture_and_calibrate", "capture_views",
    "CalibrationError", "CalibrationFormatError",
    "Extrinsics", "load_extrinsics", "save_extrinsics",
    "METHODS", "SETUPS", "HandEyeOptions", "HandEyeResult", "calibrate_hand_eye",
    "Intrinsics", "calibrate_intrinsics",
    "CapturedView", "ViewSet", "load_views", "save_views",
]
