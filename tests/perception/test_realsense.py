"""The live RealSense source against a stand-in for Open3D's wrapper (tests/perception/fake_realsense.py):
warm-up frames dropped, a clear error on an empty frame or a failed capture, the stream's intrinsics
checked against the calibration file's, lens distortion undistorted or refused, the color format."""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.errors import ConfigError
from perception.camera_checks import CameraError, CameraOptions, distortion_shift
from perception.frames import Intrinsics
from perception.sources import CameraNotFoundError, RealSenseSource
from tests.perception.fake_realsense import FakeCamera, make_io

NAME = r"RealSense Intel RealSense D435 \(serial 123456\)"


def source(camera: FakeCamera, **kwargs) -> RealSenseSource:
    return RealSenseSource(io=make_io(camera), **kwargs)


def calibrated(camera: FakeCamera, **change) -> Intrinsics:
    values = dict(fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy, width=camera.width, height=camera.height)
    values.update(change)
    return Intrinsics(**values)


def test_warm_up_frames_are_dropped_before_the_first_frame_is_delivered():
    cam = FakeCamera()
    src = source(cam)  # default: 30 frames while auto exposure settles
    assert cam.captures == 30
    f = src.read()
    assert f.depth[0, 0] == pytest.approx(1.030)  # frame 30, the first one kept
    assert f.color.shape == (48, 64, 3) and f.color.dtype == np.uint8
    cam = FakeCamera()
    assert source(cam, options=CameraOptions(warmup_frames=5)).read().depth[0, 0] == pytest.approx(1.005)
    with pytest.raises(ConfigError, match="warmup_frames"):
        CameraOptions(warmup_frames=-1)


def test_an_empty_frame_after_the_capture_wait_is_a_camera_error_naming_the_camera_and_the_timeout():
    cam = FakeCamera(frames=lambda k: None if k >= 32 else FakeCamera().frame(k))
    src = source(cam)
    src.read()
    src.read()
    with pytest.raises(CameraError, match=NAME + r" delivered no frame within librealsense's 5 s wait"):
        src.read()
    # during the warm-up too: the source is not handed out, and the capture is stopped
    cam = FakeCamera(frames=lambda k: None)
    with pytest.raises(CameraError, match=NAME + r" delivered no frame within .*5 s"):
        source(cam)
    assert cam.stopped


def test_a_failed_capture_and_a_frame_of_the_wrong_size_are_camera_errors():
    def fails(k):
        raise RuntimeError("[Open3D Error] CaptureFrame() failed: RS2_EXCEPTION_TYPE_IO: frame didn't arrive")

    cam = FakeCamera(frames=lambda k: fails(k) if k >= 30 else FakeCamera().frame(k))
    with pytest.raises(CameraError, match=NAME + r": capture failed: .*didn't arrive"):
        source(cam).read()
    small = FakeCamera(frames=lambda k: (np.zeros((24, 32, 3), np.uint8), np.zeros((24, 32), np.uint16)))
    with pytest.raises(CameraError, match=NAME + r": a frame of color \(24, 32, 3\).* for a 64x48 stream"):
        source(small, options=CameraOptions(warmup_frames=0)).read()


def test_no_camera_is_still_camera_not_found():
    with pytest.raises(CameraNotFoundError, match="no RealSense camera found"):
        source(FakeCamera(connected=False))


def test_intrinsics_are_checked_against_the_calibration_and_both_values_are_named():
    cam = FakeCamera()
    src = source(cam, calibrated=calibrated(cam, fx=60.5, cx=31.8))  # within 1 % of f / of the image size
    assert src.intrinsics.fx == 60.0
    assert cam.configs[-1]["color_resolution"] == "64,48"  # asked for the calibrated resolution
    cam = FakeCamera()
    with pytest.raises(CameraError, match=NAME + r": .*intrinsics differ .*fx 60.00 vs 62.00 px") as err:
        source(cam, calibrated=calibrated(cam, fx=62.0))
    assert "1.0%" in str(err.value) and cam.stopped and cam.captures == 0
    cam = FakeCamera()
    with pytest.raises(CameraError, match=r"image 64x48 vs 128x96.*cx 31.50 vs 63.50 px.*resolution 128x96"):
        source(cam, calibrated=Intrinsics(120.0, 120.0, 63.5, 47.5, 128, 96))
    # a looser tolerance lets the same camera through
    cam = FakeCamera()
    source(cam, calibrated=calibrated(cam, fx=62.0), options=CameraOptions(intrinsics_tolerance=0.05))


def test_the_calibration_files_intrinsics_and_distortion_are_read_with_the_extrinsics(monkeypatch, tmp_path):
    import sys
    import types

    K = types.SimpleNamespace(fx=60.0, fy=60.0, cx=31.5, cy=23.5, width=64, height=48, distortion=(0.4, 0.0, 0.0, 0.0))

    class FakeExtrinsics:
        intrinsics = K
        T_base_camera = np.eye(4)

    fake = types.ModuleType("calibration.extrinsics")
    fake.load_extrinsics = lambda path: FakeExtrinsics()
    monkeypatch.setitem(sys.modules, "calibration.extrinsics", fake)
    with pytest.raises(CameraError, match=r"lens distortion \[0.4, 0.0, 0.0, 0.0\] moves pixels by up to"):
        source(FakeCamera(), extrinsics_path=tmp_path / "ext.json", options=CameraOptions(undistort=False))
    K.fx = 70.0
    with pytest.raises(CameraError, match=r"fx 60.00 vs 70.00 px"):
        source(FakeCamera(), extrinsics_path=tmp_path / "ext.json")


# a 160 x 120 camera with barrel distortion: about 9 px at the corners
LENS = dict(width=160, height=120, fx=150.0, fy=150.0, cx=79.5, cy=59.5)
K1 = (-0.2, 0.0, 0.0, 0.0, 0.0)
IDEAL = (130.0, 95.0)  # where a point appears in the ideal pinhole image


def _distorted(p):
    x, y = (p[0] - LENS["cx"]) / LENS["fx"], (p[1] - LENS["cy"]) / LENS["fy"]
    s = 1.0 + K1[0] * (x * x + y * y)
    return x * s * LENS["fx"] + LENS["cx"], y * s * LENS["fy"] + LENS["cy"]


def _dot_frames(k):
    u, v = (int(round(c)) for c in _distorted(IDEAL))
    color = np.zeros((120, 160, 3), np.uint8)
    depth = np.zeros((120, 160), np.uint16)
    color[v - 1 : v + 2, u - 1 : u + 2] = 255
    depth[v - 1 : v + 2, u - 1 : u + 2] = 1234
    return color, depth


def test_lens_distortion_is_undistorted_to_the_pinhole_camera_or_refused():
    cam = FakeCamera(frames=_dot_frames, **LENS)
    K = calibrated(cam)
    assert distortion_shift(K.matrix(), K1, 160, 120) > 5.0
    assert np.hypot(*np.subtract(_distorted(IDEAL), IDEAL)) > 2.0  # the dot is well off its ideal pixel
    f = source(cam, calibrated=K, distortion=K1).read()
    vs, us = np.nonzero(f.color[..., 0] > 64)
    assert np.hypot(us.mean() - IDEAL[0], vs.mean() - IDEAL[1]) < 1.0  # back where the pinhole sees it
    dv, du = np.nonzero(f.depth)
    assert (
        np.all(f.depth[dv, du] == pytest.approx(1.234)) and np.hypot(du.mean() - IDEAL[0], dv.mean() - IDEAL[1]) < 1.5
    )
    with pytest.raises(CameraError, match=NAME + r": the lens distortion .* up to \d+\.\d px \(tolerance 0.5 px\)"):
        source(
            FakeCamera(frames=_dot_frames, **LENS), calibrated=K, distortion=K1, options=CameraOptions(undistort=False)
        )
    # distortion below the tolerance is left alone: the frame is the stream's
    tiny = (-1e-4, 0.0, 0.0, 0.0)
    f = source(FakeCamera(frames=_dot_frames, **LENS), calibrated=K, distortion=tiny).read()
    assert np.array_equal(f.color, _dot_frames(0)[0])


def test_blue_first_color_is_turned_to_rgb_and_an_unsupported_format_is_refused():
    def bgr(k):
        color = np.zeros((48, 64, 3), np.uint8)
        color[..., 0] = 200  # blue, in a BGR8 stream
        return color, np.full((48, 64), 1000, np.uint16)

    f = source(FakeCamera(color_format="BGR8", frames=bgr)).read()
    assert f.color[0, 0].tolist() == [0, 0, 200]
    with pytest.raises(CameraError, match=NAME + r": color format 'YUYV' is not supported"):
        source(FakeCamera(color_format="YUYV"))
