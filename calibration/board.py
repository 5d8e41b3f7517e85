"""ChArUco board description, detection (cv2.aruco.CharucoDetector) and board pose (PnP)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from calibration.errors import CalibrationError
from calibration.intrinsics import Intrinsics
from calibration.transforms import from_rvec_tvec
from casco_robot.errors import ConfigError

DICTIONARIES = tuple(sorted(name for name in dir(cv2.aruco) if name.startswith("DICT_")))


@dataclass(frozen=True)
class CharucoBoardSpec:
    """A printed ChArUco board.

    The default is 7 x 5 squares of 40 mm with 30 mm DICT_5X5_100 markers (280 x 200 mm,
    24 inner corners), printed at 100 % on A3. Measure a printed square with a caliper and
    put the measured value in square_length: the scale of every result follows it.

    Fields:
        squares_x, squares_y: number of chessboard squares along the board's x and y axes.
        square_length: side of a chessboard square in metres.
        marker_length: side of an ArUco marker in metres (smaller than square_length).
        dictionary: an OpenCV predefined dictionary name, e.g. "DICT_5X5_100".
        legacy_pattern: True for boards made by OpenCV < 4.6 or calib.io with an even
            number of rows (their marker layout differs; a mismatch detects no corners).

    Board frame: origin at the outer corner of the first square, x along squares_x,
    y along squares_y, z out of the printed side's back (OpenCV's convention).
    """

    squares_x: int = 7
    squares_y: int = 5
    square_length: float = 0.040
    marker_length: float = 0.030
    dictionary: str = "DICT_5X5_100"
    legacy_pattern: bool = False

    def __post_init__(self) -> None:
        for name in ("squares_x", "squares_y"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 2:
                raise ConfigError(f"board field '{name}': must be an integer >= 2, got {v!r}")
        for name in ("square_length", "marker_length"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise ConfigError(f"board field '{name}': must be a positive length in metres, got {v!r}")
        if self.marker_length >= self.square_length:
            raise ConfigError(
                f"board field 'marker_length': {self.marker_length} must be smaller than "
                f"square_length {self.square_length}"
            )
        if self.dictionary not in DICTIONARIES:
            raise ConfigError(
                f"board field 'dictionary': unknown {self.dictionary!r}; valid: {', '.join(DICTIONARIES)}"
            )
        n_markers = (self.squares_x * self.squares_y) // 2
        dict_size = int(self.dictionary.rsplit("_", 1)[-1]) if self.dictionary.rsplit("_", 1)[-1].isdigit() else None
        if dict_size is not None and n_markers > dict_size:
            raise ConfigError(
                f"board field 'dictionary': {self.dictionary} has {dict_size} markers, the board needs {n_markers}"
            )

    @property
    def size(self) -> tuple[float, float]:
        """Board extent (x, y) in metres."""
        return (self.squares_x * self.square_length, self.squares_y * self.square_length)

    @property
    def center(self) -> np.ndarray:
        """Centre of the board in the board frame (used for position residuals)."""
        return np.array([self.size[0] / 2.0, self.size[1] / 2.0, 0.0])

    @property
    def corner_count(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def make(self) -> cv2.aruco.CharucoBoard:
        board = cv2.aruco.CharucoBoard(
            (self.squares_x, self.squares_y),
            float(self.square_length),
            float(self.marker_length),
            cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)),
        )
        board.setLegacyPattern(self.legacy_pattern)
        return board

    def to_dict(self) -> dict[str, Any]:
        return {
            "squares_x": self.squares_x,
            "squares_y": self.squares_y,
            "square_length": self.square_length,
            "marker_length": self.marker_length,
            "dictionary": self.dictionary,
            "legacy_pattern": self.legacy_pattern,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CharucoBoardSpec:
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"board: unknown field(s) {sorted(unknown)}; valid: {sorted(cls.__dataclass_fields__)}")
        return cls(**d)


@dataclass(frozen=True)
class BoardDetection:
    """ChArUco corners found in one image.

    Fields:
        ids: (N,) charuco corner ids.
        image_points: (N, 2) sub-pixel corner positions.
        object_points: (N, 3) the same corners in the board frame (metres).
        markers: number of ArUco markers decoded.
    """

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    markers: int

    @property
    def count(self) -> int:
        return int(len(self.ids))


@dataclass(frozen=True)
class BoardPose:
    """Board pose in the camera frame from one view, with its PnP reprojection RMS (pixels)."""

    T_camera_board: np.ndarray
    rms_px: float
    corners: int


class BoardDetector:
    """Detects a ChArUco board and estimates its pose; build once, call per image."""

    def __init__(self, spec: CharucoBoardSpec, *, min_corners: int = 8) -> None:
        """min_corners: fewest ChArUco corners a view needs to count (PnP needs 4; more is steadier)."""
        if min_corners < 4:
            raise ConfigError(f"min_corners must be >= 4 (PnP needs four points), got {min_corners}")
        self.spec = spec
        self.min_corners = int(min_corners)
        self.board = spec.make()
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        self._detector = cv2.aruco.CharucoDetector(self.board, cv2.aruco.CharucoParameters(), params)

    def detect(self, image: np.ndarray) -> BoardDetection:
        """Corners in an image (grey HxW or RGB HxWx3 uint8); zero corners if there is no board."""
        gray = _to_gray(image)
        corners, ids, _, marker_ids = self._detector.detectBoard(gray)
        markers = 0 if marker_ids is None else int(len(marker_ids))
        if ids is None or len(ids) == 0:
            empty = np.zeros((0,), dtype=int)
            return BoardDetection(empty, np.zeros((0, 2)), np.zeros((0, 3)), markers)
        # The stub types detectedCorners as a sequence of arrays (a Board's marker corners); a CharucoBoard
        # takes its chessboard corners as one array, which is what detectBoard returns.
        obj, img = self.board.matchImagePoints(corners, ids)  # type: ignore[call-overload]
        return BoardDetection(
            np.asarray(ids, dtype=int).ravel(),
            np.asarray(img, dtype=float).reshape(-1, 2),
            np.asarray(obj, dtype=float).reshape(-1, 3),
            markers,
        )

    def usable(self, detection: BoardDetection) -> str | None:
        """None if the detection can give a pose, else why not."""
        if detection.count < self.min_corners:
            return f"{detection.count} ChArUco corners, need at least {self.min_corners}"
        # Collinear corners (one row visible) leave the board's rotation about that row free.
        centred = detection.object_points[:, :2] - detection.object_points[:, :2].mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] < 0.5 * self.spec.square_length:
            return "ChArUco corners are (nearly) collinear"
        return None

    def estimate_pose(self, detection: BoardDetection, intrinsics: Intrinsics) -> BoardPose:
        """Board pose T_camera_board by planar PnP (IPPE) refined with Levenberg-Marquardt.

        Raises CalibrationError if the detection is not usable.
        """
        why = self.usable(detection)
        if why is not None:
            raise CalibrationError(f"board pose: {why}")
        obj = detection.object_points.astype(np.float64)
        img = detection.image_points.astype(np.float64)
        K, dist = intrinsics.camera_matrix, intrinsics.dist_coeffs
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            raise CalibrationError("board pose: solvePnP failed")
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
        proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
        T = from_rvec_tvec(rvec, tvec)
        if T[2, 3] <= 0:
            raise CalibrationError("board pose: board lies behind the camera")
        return BoardPose(T, rms, detection.count)


def _to_gray(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise CalibrationError(f"image must be uint8, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    raise CalibrationError(f"image must be HxW or HxWx3, got shape {image.shape}")
