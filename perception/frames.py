"""RGB-D frames: color, metric depth, pinhole intrinsics, timestamp and the camera pose in the robot base frame.

Camera frame convention (OpenCV / RealSense): x right, y down, z forward along the optical axis.
Depth is the z coordinate in that frame (not the ray length), in meters; 0 or NaN = no measurement.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from casco_robot.errors import CascoError

if TYPE_CHECKING:
    from calibration.extrinsics import Extrinsics


class FrameError(CascoError):
    """A frame is malformed or unusable (wrong shape or dtype, no valid depth, bad pose)."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; ``width`` x ``height`` is the image size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise FrameError(f"intrinsics: focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")
        if not (int(self.width) > 0 and int(self.height) > 0):
            raise FrameError(f"intrinsics: image size must be positive, got {self.width}x{self.height}")

    @staticmethod
    def from_fov(width: int, height: int, fov_x_deg: float) -> Intrinsics:
        """Square pixels, principal point at the image center, horizontal field of view ``fov_x_deg``."""
        f = float(0.5 * width / np.tan(np.radians(fov_x_deg) / 2.0))
        return Intrinsics(f, f, (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_json(self) -> dict[str, Any]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}

    @staticmethod
    def from_json(d: dict[str, Any]) -> Intrinsics:
        """Intrinsics from their JSON object; FrameError naming a field that is not a finite number of pixels
        (fx, fy, cx, cy) or a whole positive number of pixels (width, height: not 640.7, not "640")."""
        for k in ("fx", "fy", "cx", "cy"):
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise FrameError(f"intrinsics.{k}: expected a finite number of pixels, got {v!r}")
        for k in ("width", "height"):
            v = d[k]
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise FrameError(f"intrinsics.{k}: expected a whole positive number of pixels, got {v!r}")
        return Intrinsics(
            float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]), int(d["width"]), int(d["height"])
        )


def check_transform(T: npt.ArrayLike, what: str = "T_base_camera") -> np.ndarray:
    """``T`` as a 4x4 float rigid transform, or FrameError naming what is wrong with it."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise FrameError(f"{what}: expected a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise FrameError(f"{what}: contains NaN or inf")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0 or not np.allclose(T[3], [0, 0, 0, 1]):
        off = max(float(np.abs(R.T @ R - np.eye(3)).max()), float(np.abs(T[3] - [0, 0, 0, 1]).max()))
        raise FrameError(
            f"{what}: not a rigid transform (rotation block must be orthonormal with det +1, last row 0 0 0 1; "
            f"it is {off:.2g} off, det {np.linalg.det(R):.4g}); write it with all its digits"
        )
    return T


def check_joints(q: npt.ArrayLike, what: str = "joints") -> np.ndarray:
    """``q`` as a 1-D float array of finite joint angles (rad), or FrameError naming what is wrong."""
    try:
        a = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise FrameError(f"{what}: expected a list of joint angles in radians, got {q!r}") from None
    if a.ndim != 1 or len(a) == 0 or not np.all(np.isfinite(a)):
        raise FrameError(f"{what}: expected a list of finite joint angles in radians, got {q!r}")
    return a


@dataclass(eq=False)
class Frame:
    """One RGB-D frame.

    ``instance_ids`` (H x W int32, -1 = background or static) and ``instance_labels``
    (id -> label) are ground truth that only the simulated camera provides; they let the
    offline pipeline label segments the way a perfect detector would.
    """

    color: np.ndarray  # H x W x 3 uint8, RGB
    depth: np.ndarray  # H x W float32, meters; 0 or NaN = missing
    intrinsics: Intrinsics
    timestamp: float = 0.0  # s
    T_base_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    instance_ids: np.ndarray | None = None
    instance_labels: dict[int, str] | None = None
    # the arm's joints (rad) when the frame was taken, None = not read: a wrist camera's pose came from them,
    # and the arm's own points are masked at them (None: at the scene's start joints)
    joints: np.ndarray | None = None

    def __post_init__(self) -> None:
        h, w = self.intrinsics.height, self.intrinsics.width
        self.color = np.asarray(self.color)
        self.depth = np.asarray(self.depth)
        if self.color.shape != (h, w, 3) or self.color.dtype != np.uint8:
            raise FrameError(
                f"frame color: expected ({h}, {w}, 3) uint8 (from the intrinsics), got {self.color.shape} {self.color.dtype}"
            )
        if self.depth.shape != (h, w):
            raise FrameError(f"frame depth: expected shape ({h}, {w}) (from the intrinsics), got {self.depth.shape}")
        if not np.issubdtype(self.depth.dtype, np.floating):
            raise FrameError(
                f"frame depth: expected float meters, got {self.depth.dtype}; convert uint16 with depth_from_uint16"
            )
        self.depth = self.depth.astype(np.float32, copy=False)
        self.T_base_camera = check_transform(self.T_base_camera)
        if self.instance_ids is not None:
            self.instance_ids = np.asarray(self.instance_ids)
            if self.instance_ids.shape != (h, w) or not np.issubdtype(self.instance_ids.dtype, np.integer):
                raise FrameError(
                    f"frame instance_ids: expected ({h}, {w}) integers, got {self.instance_ids.shape} {self.instance_ids.dtype}"
                )
            self.instance_ids = self.instance_ids.astype(np.int32, copy=False)
        if self.joints is not None:
            self.joints = check_joints(self.joints)

    def valid_depth(self) -> np.ndarray:
        """Boolean mask of pixels with a finite, positive depth."""
        d = self.depth
        return np.isfinite(d) & (d > 0)


def depth_from_uint16(raw: np.ndarray, depth_scale: float) -> np.ndarray:
    """uint16 depth counts to float32 meters; ``depth_scale`` is counts per meter (RealSense default 1000)."""
    if depth_scale <= 0:
        raise FrameError(f"depth_scale must be > 0 counts per meter, got {depth_scale}")
    d = np.asarray(raw).astype(np.float32) / np.float32(depth_scale)
    return d


def depth_to_uint16(depth: np.ndarray, depth_scale: float) -> np.ndarray:
    """Float meters to uint16 counts; missing (0/NaN) -> 0, beyond the range -> 0 (no measurement)."""
    d = np.nan_to_num(np.asarray(depth, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    counts = np.round(d * depth_scale)
    counts[(counts < 0) | (counts > 65535)] = 0
    return counts.astype(np.uint16)


def _load_extrinsics(path: str | os.PathLike) -> Extrinsics:
    try:
        from calibration.extrinsics import load_extrinsics
    except ImportError as e:
        raise FrameError(
            f"cannot read extrinsics file {path}: calibration.extrinsics is not available ({e}); pass T_base_camera as a 4x4 matrix"
        ) from None
    return load_extrinsics(path)


WRIST_NEEDS_JOINTS = (
    "an eye-in-hand camera needs the arm's joints at each frame (its pose is the flange's, by forward kinematics)"
)


@dataclass(frozen=True)
class CameraMount:
    """Where a calibrated camera is: fixed in the robot base frame (eye-to-hand, ``T`` = T_base_camera) or
    on the flange (eye-in-hand, ``T`` = T_flange_camera), where its pose follows the arm's joints."""

    T: np.ndarray
    on_flange: bool = False

    def pose(self, joints: npt.ArrayLike | None = None) -> np.ndarray:
        """T_base_camera; on the flange: T_base_flange(joints) @ T_flange_camera (the default robot's
        forward kinematics), FrameError when ``joints`` is None."""
        if not self.on_flange:
            return self.T.copy()
        if joints is None:
            raise FrameError(WRIST_NEEDS_JOINTS)
        from casco_robot.robot import default_robot

        T_base_flange = default_robot().flange_pose(check_joints(joints))
        return check_transform(T_base_flange @ self.T, "T_base_flange @ T_flange_camera")


def load_camera_mount(path: str | os.PathLike) -> CameraMount:
    """The camera's mount from a calibration extrinsics file: eye-to-hand (fixed) or eye-in-hand (wrist)."""
    ext = _load_extrinsics(path)
    if getattr(ext, "setup", "eye-to-hand") == "eye-in-hand":
        return CameraMount(check_transform(ext.T_camera, f"{path}: T_flange_camera"), on_flange=True)
    return CameraMount(check_transform(ext.T_base_camera, f"{path}: T_base_camera"))


def load_T_base_camera(path: str | os.PathLike, T_base_flange: npt.ArrayLike | None = None) -> np.ndarray:
    """T_base_camera from a calibration extrinsics file (``calibration.extrinsics.load_extrinsics``).

    An eye-in-hand camera needs the current flange pose ``T_base_flange`` (forward kinematics).
    Imported lazily so that perception works without the calibration package; then pass the
    4x4 matrix directly instead.
    """
    ext = _load_extrinsics(path)
    if hasattr(ext, "camera_in_base"):
        T = ext.camera_in_base(None if T_base_flange is None else check_transform(T_base_flange, "T_base_flange"))
    else:
        T = ext.T_base_camera
    return check_transform(T, f"{path}: T_base_camera")


def load_intrinsics(path: str | os.PathLike) -> Intrinsics:
    """The pinhole intrinsics stored in a calibration extrinsics file (distortion is not modelled here)."""
    k = _load_extrinsics(path).intrinsics
    return Intrinsics(float(k.fx), float(k.fy), float(k.cx), float(k.cy), int(k.width), int(k.height))


def load_distortion(path: str | os.PathLike) -> tuple[float, ...]:
    """The lens distortion coefficients (OpenCV's k1, k2, p1, p2[, k3, ...]) stored with the intrinsics in a
    calibration extrinsics file; () when it records none."""
    k = _load_extrinsics(path).intrinsics
    return tuple(float(d) for d in getattr(k, "distortion", ()))


def measured_depth(f: Frame, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each point's depth in frame ``f`` and the depth ``f`` measured at its pixel: (inside, z, measured),
    measured 0 where the pixel has no valid depth or the point projects outside the image."""
    T = np.linalg.inv(f.T_base_camera)
    pc = points @ T[:3, :3].T + T[:3, 3]
    K = f.intrinsics
    z = pc[:, 2]
    ok = z > 0.05
    u = np.full(len(points), -1)
    v = np.full(len(points), -1)
    u[ok] = np.round(pc[ok, 0] / z[ok] * K.fx + K.cx).astype(int)
    v[ok] = np.round(pc[ok, 1] / z[ok] * K.fy + K.cy).astype(int)
    inside = ok & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    d = np.zeros(len(points))
    d[inside] = np.nan_to_num(f.depth[v[inside], u[inside]].astype(float), nan=0.0)
    return inside, z, d
