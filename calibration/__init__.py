"""calibration package of casco-robot: ChArUco detection, intrinsics, hand-eye calibration, extrinsics files.

Perception reads the result with ``load_extrinsics(path) -> Extrinsics``.

Every name below is importable from here and imported from its module on first use, so
``import calibration`` does not load OpenCV. Units: m and rad; ``Extrinsics.T_camera`` is T_base_camera (eye-to-hand) or T_flange_camera
(eye-in-hand), a 4 x 4 transform of camera-frame points (OpenCV: x right, y down, z forward).
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "BoardDetection": "calibration.board",
    "BoardDetector": "calibration.board",
    "BoardPose": "calibration.board",
    "CharucoBoardSpec": "calibration.board",
    "CalibrationOptions": "calibration.calibrate",
    "CalibrationResult": "calibration.calibrate",
    "calibrate_views": "calibration.calibrate",
    "CalibrationBackend": "calibration.capture",
    "CalibrationCamera": "calibration.capture",
    "capture_and_calibrate": "calibration.capture",
    "capture_views": "calibration.capture",
    "CalibrationError": "calibration.errors",
    "CalibrationFormatError": "calibration.errors",
    "Extrinsics": "calibration.extrinsics",
    "load_extrinsics": "calibration.extrinsics",
    "save_extrinsics": "calibration.extrinsics",
    "METHODS": "calibration.handeye",
    "SETUPS": "calibration.handeye",
    "HandEyeOptions": "calibration.handeye",
    "HandEyeResult": "calibration.handeye",
    "calibrate_hand_eye": "calibration.handeye",
    "Intrinsics": "calibration.intrinsics",
    "calibrate_intrinsics": "calibration.intrinsics",
    "CapturedView": "calibration.views",
    "ViewSet": "calibration.views",
    "load_views": "calibration.views",
    "save_views": "calibration.views",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
