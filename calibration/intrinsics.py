"""Pinhole camera intrinsics: from camera metadata, or calibrated from ChArUco board views."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from calibration.errors import CalibrationError

#: Lengths OpenCV accepts for a distortion vector (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]).
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with OpenCV's distortion model.

    Fields:
        width, height: image size in pixels.
        fx, fy: focal lengths in pixels.
        cx, cy: principal point in pixels (OpenCV convention: pixel centres at integer coordinates).
        distortion: OpenCV distortion coefficients (k1, k2, p1, p2[, k3, ...]); empty means none.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = field(default=())

    def __post_init__(self) -> None:
        problems = validate_intrinsics_values(
            self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion
        )
        if problems:
            name, problem = problems[0]
            raise CalibrationError(f"intrinsics field '{name}': {problem}")
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion as OpenCV wants it (five zeros when there is none)."""
        return np.array(self.distortion if self.distortion else (0.0,) * 5, dtype=float)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height), the order OpenCV uses for image sizes."""
        return (self.width, self.height)

    @classmethod
    def from_matrix(cls, K: np.ndarray, width: int, height: int, distortion: Sequence[float] = ()) -> Intrinsics:
        K = np.asarray(K, dtype=float).reshape(3, 3)
        return cls(int(width), int(height), K[0, 0], K[1, 1], K[0, 2], K[1, 2], tuple(distortion))

    @classmethod
    def from_metadata(cls, meta: Mapping[str, Any]) -> Intrinsics:
        """Intrinsics from what a camera driver reports.

        Accepts our own dict (``to_dict``), RealSense-style keys (``ppx``, ``ppy``, ``coeffs``),
        a 3x3 ``camera_matrix``/``K``, or Open3D's PinholeCameraIntrinsic JSON
        (``intrinsic_matrix``: 9 numbers, column-major).
        """
        try:
            width, height = int(meta["width"]), int(meta["height"])
            if "intrinsic_matrix" in meta:  # Open3D JSON, column-major
                K = np.asarray(meta["intrinsic_matrix"], dtype=float).reshape(3, 3).T
            elif "camera_matrix" in meta or "K" in meta:
                K = np.asarray(meta.get("camera_matrix", meta.get("K")), dtype=float).reshape(3, 3)
            else:
                K = np.array(
                    [
                        [float(meta["fx"]), 0.0, float(meta.get("cx", meta.get("ppx")))],
                        [0.0, float(meta["fy"]), float(meta.get("cy", meta.get("ppy")))],
                        [0.0, 0.0, 1.0],
                    ]
                )
            dist = meta.get("distortion", meta.get("coeffs", meta.get("dist_coeffs", ())))
            dist = tuple(float(d) for d in (dist or ()))
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(
                f"camera metadata lacks usable intrinsics ({exc!r}); need width, height and "
                "fx, fy, cx|ppx, cy|ppy, or camera_matrix/K, or intrinsic_matrix"
            ) from exc
        # Drivers report zeros for undistorted streams; keep those as 'no distortion'.
        if dist and not any(dist):
            dist = ()
        return cls.from_matrix(K, width, height, dist)

    @classmethod
    def from_open3d(cls, intrinsic: Any) -> Intrinsics:
        """From an ``open3d.camera.PinholeCameraIntrinsic`` (duck-typed: width, height, intrinsic_matrix)."""
        return cls.from_matrix(np.asarray(intrinsic.intrinsic_matrix), intrinsic.width, intrinsic.height)

    def to_dict(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "distortion": list(self.distortion),
        }


def validate_intrinsics_values(
    width: Any, height: Any, fx: Any, fy: Any, cx: Any, cy: Any, distortion: Any
) -> list[tuple[str, str]]:
    """(field, problem) for every bad value; empty if all are valid."""
    problems: list[tuple[str, str]] = []
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
            problems.append((name, f"must be a positive integer, got {v!r}"))
    for name, v in (("fx", fx), ("fy", fy)):
        if not _finite_number(v) or v <= 0:
            problems.append((name, f"must be a positive number of pixels, got {v!r}"))
    for name, v in (("cx", cx), ("cy", cy)):
        if not _finite_number(v):
            problems.append((name, f"must be a finite number, got {v!r}"))
    try:
        dist = list(distortion)
    except TypeError:
        problems.append(("distortion", f"must be a list of numbers, got {distortion!r}"))
        return problems
    if len(dist) not in DISTORTION_LENGTHS:
        problems.append(("distortion", f"must have one of {DISTORTION_LENGTHS} coefficients, got {len(dist)}"))
    elif not all(_finite_number(d) for d in dist):
        problems.append(("distortion", f"must be finite numbers, got {dist!r}"))
    return problems


def _finite_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)


@dataclass(frozen=True)
class IntrinsicsCalibration:
    """Result of calibrating intrinsics: the camera and the RMS reprojection error (px) over all corners."""

    intrinsics: Intrinsics
    rms_px: float
    views_used: int


def calibrate_intrinsics(
    object_points: Sequence[np.ndarray],
    image_points: Sequence[np.ndarray],
    image_size: tuple[int, int],
    *,
    distortion_model: str = "k1k2p1p2k3",
    max_rms_px: float = 2.0,
) -> IntrinsicsCalibration:
    """Calibrate a camera from matched ChArUco corners of several board views (cv2.calibrateCamera).

    object_points[i] is (N_i, 3) board coordinates, image_points[i] is (N_i, 2) pixels;
    image_size is (width, height). distortion_model 'none' fixes all distortion to zero,
    'k1k2' keeps only the two radial terms, 'k1k2p1p2k3' is OpenCV's default five.
    Raises CalibrationError for fewer than 3 views or an RMS above max_rms_px.
    """
    if len(object_points) != len(image_points):
        raise CalibrationError("calibrate_intrinsics: object_points and image_points differ in length")
    if len(object_points) < 3:
        raise CalibrationError(f"calibrate_intrinsics: need at least 3 board views, got {len(object_points)}")
    flags = {
        "none": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
        "k1k2": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
        "k1k2p1p2k3": 0,
    }.get(distortion_model)
    if flags is None:
        raise CalibrationError(
            f"calibrate_intrinsics: unknown distortion_model {distortion_model!r}; valid: none, k1k2, k1k2p1p2k3"
        )
    obj = [np.asarray(o, dtype=np.float32).reshape(-1, 1, 3) for o in object_points]
    img = [np.asarray(p, dtype=np.float32).reshape(-1, 1, 2) for p in image_points]
    w, h = int(image_size[0]), int(image_size[1])
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, (w, h), None, None, flags=flags)
    if not np.isfinite(rms) or rms > max_rms_px:
        raise CalibrationError(
            f"calibrate_intrinsics: reprojection RMS {rms:.3f} px exceeds {max_rms_px} px; "
            "check the board description and the views"
        )
    dist = np.asarray(dist, dtype=float).ravel()[:5]
    return IntrinsicsCalibration(Intrinsics.from_matrix(K, w, h, tuple(dist)), float(rms), len(obj))
