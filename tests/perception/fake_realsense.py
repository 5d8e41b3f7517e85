"""A stand-in for Open3D's RealSense wrapper (``open3d.t.io``): ``RealSenseSensor`` and
``RealSenseSensorConfig`` as perception.sources.RealSenseSource uses them, serving scripted frames.

It returns Open3D's own types where the real wrapper does: ``RGBDVideoMetadata`` with a
``PinholeCameraIntrinsic`` from ``get_metadata``, ``t.geometry.RGBDImage`` from ``capture_frame``
(an empty one when no frame came within librealsense's wait, as Open3D returns it), and raises
RuntimeError where Open3D's ``LogError`` would.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d

# frame k -> (color H x W x 3 uint8, depth H x W uint16 counts); None: no frame in time; an exception: raised
FrameScript = Callable[[int], "tuple[np.ndarray, np.ndarray] | None"]


@dataclass
class FakeCamera:
    width: int = 64
    height: int = 48
    fx: float = 60.0
    fy: float = 60.0
    cx: float = 31.5
    cy: float = 23.5
    device_name: str = "Intel RealSense D435"
    serial: str = "123456"
    color_format: str = "RGB8"
    depth_scale: float = 1000.0
    frames: FrameScript | None = None
    connected: bool = True
    captures: int = 0
    started: bool = False
    stopped: bool = False
    configs: list[dict[str, str]] = field(default_factory=list)

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        if self.frames is not None:
            return self.frames(k)
        color = np.full((self.height, self.width, 3), k % 256, np.uint8)
        return color, np.full((self.height, self.width), 1000 + k, np.uint16)  # depth 1 m + k mm: frame k


def rgbd(color: np.ndarray, depth: np.ndarray) -> o3d.t.geometry.RGBDImage:
    return o3d.t.geometry.RGBDImage(
        o3d.t.geometry.Image(np.ascontiguousarray(color)), o3d.t.geometry.Image(np.ascontiguousarray(depth))
    )


def make_io(camera: FakeCamera) -> types.SimpleNamespace:
    """The ``io`` module RealSenseSource takes, serving ``camera``."""

    class RealSenseSensorConfig:
        def __init__(self, config: dict[str, str] | None = None) -> None:
            self.config = dict(config or {})

    class RealSenseSensor:
        @staticmethod
        def enumerate_devices() -> list[str]:
            return [camera.serial] if camera.connected else []

        def init_sensor(self, config: RealSenseSensorConfig, index: int = 0, filename: str = "") -> bool:
            camera.configs.append(config.config)
            return True

        def start_capture(self, start_record: bool = False) -> bool:
            camera.started = True
            return True

        def stop_capture(self) -> None:
            camera.stopped = True

        def get_metadata(self) -> o3d.t.io.RGBDVideoMetadata:
            md = o3d.t.io.RGBDVideoMetadata()
            md.device_name, md.serial_number = camera.device_name, camera.serial
            md.width, md.height, md.depth_scale = camera.width, camera.height, camera.depth_scale
            md.color_format = camera.color_format
            md.intrinsics = o3d.camera.PinholeCameraIntrinsic(
                camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy
            )
            return md

        def capture_frame(self, wait: bool = True, align_depth_to_color: bool = True) -> o3d.t.geometry.RGBDImage:
            k = camera.captures
            camera.captures += 1
            f = camera.frame(k)
            if f is None:
                return o3d.t.geometry.RGBDImage()  # what Open3D returns when try_wait_for_frames timed out
            return rgbd(*f)

        def get_timestamp(self) -> int:
            return int(camera.captures * 33_333)  # us, 30 fps

    return types.SimpleNamespace(RealSenseSensor=RealSenseSensor, RealSenseSensorConfig=RealSenseSensorConfig)
