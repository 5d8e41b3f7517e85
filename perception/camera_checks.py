"""What a live camera's stream must agree on with its calibration file, and the lens's distortion.

The extrinsics were solved with the calibration file's intrinsics (docs/calibration.md); a stream
at another resolution, or from another camera, projects differently and every depth pixel lands
somewhere else in the robot's frame. ``check_intrinsics`` refuses a stream whose pinhole
intrinsics differ from the file's beyond ``CameraOptions.intrinsics_tolerance``, naming both.

Perception models a pinhole camera. Lens distortion (OpenCV's k1, k2, p1, p2[, k3, ...]) that moves
some pixel by more than ``CameraOptions.distortion_tolerance`` is removed from every frame
(``Undistortion``: color bilinear, depth nearest-neighbour, so no depth is invented across an
edge; depth is the z coordinate, which undistortion does not change) or, with ``undistort`` off,
refused. Open3D's RealSense wrapper reports only the pinhole intrinsics of the stream (its
``RGBDVideoMetadata`` has no distortion), so the coefficients are the calibration file's, or given.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from perception.frames import Intrinsics


class CameraError(CascoError):
    """A camera's stream cannot be used: no frame in time, a frame of the wrong size or format, or
    intrinsics or distortion that do not match the calibration. Names the camera."""


@dataclass
class CameraOptions:
    """The live camera (the ``[camera]`` table).

    ``warmup_frames``: frames dropped after the capture starts, while auto exposure and the depth
    stream settle (30: one second at 30 fps). ``intrinsics_tolerance``: largest difference between
    the stream's intrinsics and the calibration file's, as a fraction of the file's focal length
    (fx, fy) and image size (cx, cy); the image size must be the same. ``distortion_tolerance``
    (pixels): lens distortion that moves no pixel farther is ignored; more is undistorted
    (``undistort``) or refused.
    """

    warmup_frames: int = 30
    intrinsics_tolerance: float = 0.01
    distortion_tolerance: float = 0.5
    undistort: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ConfigError naming the field that is out of range."""
        w = self.warmup_frames
        if isinstance(w, bool) or not isinstance(w, int) or w < 0:
            raise ConfigError(f"CameraOptions.warmup_frames must be an integer >= 0, got {w!r}")
        for name in ("intrinsics_tolerance", "distortion_tolerance"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= 0 and math.isfinite(v)):
                raise ConfigError(f"CameraOptions.{name} must be a finite number >= 0, got {v!r}")
        if not isinstance(self.undistort, bool):
            raise ConfigError(f"CameraOptions.undistort must be true or false, got {self.undistort!r}")


def check_intrinsics(live: Intrinsics, calibrated: Intrinsics, tolerance: float, camera: str, source: str) -> None:
    """CameraError naming every intrinsic of the stream (``live``) that differs from the calibration
    file's (``calibrated``, read from ``source``) beyond ``tolerance`` (CameraOptions), both values named."""
    problems = []
    if (live.width, live.height) != (calibrated.width, calibrated.height):
        problems.append(f"image {live.width}x{live.height} vs {calibrated.width}x{calibrated.height}")
    for name, scale in (
        ("fx", calibrated.fx),
        ("fy", calibrated.fy),
        ("cx", calibrated.width),
        ("cy", calibrated.height),
    ):
        a, b = float(getattr(live, name)), float(getattr(calibrated, name))
        if abs(a - b) > tolerance * scale:
            problems.append(f"{name} {a:.2f} vs {b:.2f} px")
    if problems:
        raise CameraError(
            f"{camera}: the stream's intrinsics differ from those in {source} (stream vs file, tolerance "
            f"{tolerance:.1%} of the focal length / image size): {'; '.join(problems)}; stream at the calibrated "
            f"resolution {calibrated.width}x{calibrated.height} from the calibrated camera, or calibrate again"
        )


def distortion_shift(K: np.ndarray, coefficients: Sequence[float], width: int, height: int) -> float:
    """The farthest (pixels) the lens distortion ``coefficients`` (OpenCV's) moves a pixel of a
    ``width`` x ``height`` image with camera matrix ``K``: over a grid reaching the corners."""
    if not any(float(c) for c in coefficients):
        return 0.0
    import cv2

    xs, ys = np.meshgrid(np.linspace(0.0, width - 1.0, 17), np.linspace(0.0, height - 1.0, 13))
    pts = np.stack([xs.ravel(), ys.ravel()], -1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(pts, K, np.asarray(coefficients, float), P=K)
    return float(np.linalg.norm(ideal - pts, axis=-1).max())


class Undistortion:
    """Remaps frames of a lens with ``coefficients`` (and camera matrix ``K_lens``, the calibration's) to
    the ideal pinhole camera ``out`` (the stream's intrinsics): color bilinear, depth nearest."""

    def __init__(self, K_lens: np.ndarray, coefficients: Sequence[float], out: Intrinsics) -> None:
        import cv2

        self._cv2 = cv2
        self.map_x, self.map_y = cv2.initUndistortRectifyMap(
            np.asarray(K_lens, float),
            np.asarray(coefficients, float),
            None,
            out.matrix(),
            (out.width, out.height),
            cv2.CV_32FC1,
        )

    def color(self, img: np.ndarray) -> np.ndarray:
        cv2 = self._cv2
        return cv2.remap(img, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def depth(self, raw: np.ndarray) -> np.ndarray:
        """Raw depth counts (0 = no measurement, also where the remap leaves the image)."""
        cv2 = self._cv2
        return cv2.remap(raw, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
