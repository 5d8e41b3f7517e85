import json
import sys
import types

import cv2
import numpy as np
import pytest

from casco_robot.scenarios import tabletop
from perception.frames import Frame, FrameError, Intrinsics, load_intrinsics, load_T_base_camera
from perception.simcamera import SimulatedCamera, SimulatedSource
from perception.sources import (
    BagSource,
    CameraNotFoundError,
    FrameSource,
    RealSenseSource,
    Recorder,
    RecordingFormatError,
    RecordingSource,
    iter_frames,
)


@pytest.fixture(scope="module")
def frames():
    cam = SimulatedCamera(Intrinsics.from_fov(320, 240, 69.0), seed=3)
    return list(iter_frames(SimulatedSource(cam, tabletop(4, 5, gap=0.03), n_frames=3, fps=15.0)))


@pytest.fixture
def recording(tmp_path, frames):
    path = tmp_path / "rec"
    with Recorder(path) as rec:
        for f in frames:
            rec.write(f)
    return path


def test_simulated_source_is_a_frame_source_with_timestamps(frames):
    assert isinstance(SimulatedSource(SimulatedCamera(), tabletop(0, 2), 1), FrameSource)
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 1 / 15, 2 / 15])
    assert not np.array_equal(frames[0].depth, frames[1].depth)  # fresh noise per frame


def test_recording_round_trip_is_identical_up_to_depth_quantization(recording, frames):
    src = RecordingSource(recording)
    assert isinstance(src, FrameSource) and len(src) == 3
    back = list(iter_frames(src))
    assert len(back) == 3
    q = 0.5 / src.depth_scale
    for a, b in zip(frames, back):
        assert b.intrinsics == a.intrinsics and b.timestamp == a.timestamp
        assert np.array_equal(b.color, a.color)
        assert np.array_equal(b.T_base_camera, a.T_base_camera)
        assert np.array_equal(b.depth > 0, a.depth > 0)
        assert np.abs(b.depth - a.depth).max() <= q + 1e-6
        assert np.array_equal(b.instance_ids, a.instance_ids)
        assert b.instance_labels == a.instance_labels
    assert src.read() is None


def test_recorder_copies_any_source_and_refuses_to_overwrite(tmp_path, frames):
    n = Recorder(tmp_path / "r2").record(
        SimulatedSource(SimulatedCamera(Intrinsics.from_fov(64, 48, 69.0)), tabletop(0, 2), n_frames=4), max_frames=2
    )
    assert n == 2 and len(RecordingSource(tmp_path / "r2")) == 2
    with pytest.raises(FrameError, match="already holds a recording"):
        Recorder(tmp_path / "r2")
    rec = Recorder(tmp_path / "r3")
    rec.write(frames[0])
    with pytest.raises(FrameError, match="intrinsics changed"):
        rec.write(SimulatedCamera(Intrinsics.from_fov(64, 48, 69.0)).render(tabletop(0, 1)))


def _edit_manifest(path, fn):
    m = path / "recording.json"
    doc = json.loads(m.read_text())
    fn(doc)
    m.write_text(json.dumps(doc))


CORRUPTIONS = {
    "missing manifest": (lambda p: (p / "recording.json").unlink(), "recording.json.*missing", False),
    "truncated manifest": (
        lambda p: (p / "recording.json").write_text((p / "recording.json").read_text()[:50]),
        "not valid JSON",
        False,
    ),
    "wrong format": (lambda p: _edit_manifest(p, lambda d: d.update(format="something")), "field 'format'", False),
    "future version": (lambda p: _edit_manifest(p, lambda d: d.update(version=7)), "field 'version'.*version 7", False),
    "bad depth scale": (lambda p: _edit_manifest(p, lambda d: d.update(depth_scale=-1)), "field 'depth_scale'", False),
    "bad intrinsics": (lambda p: _edit_manifest(p, lambda d: d["intrinsics"].pop("fx")), "field 'intrinsics'", False),
    "missing depth image": (
        lambda p: (p / "depth" / "000001.png").unlink(),
        r"frames\[1\].depth.*does not exist",
        False,
    ),
    "bad pose": (
        lambda p: _edit_manifest(
            p, lambda d: d["frames"][0].update(T_base_camera=[[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        ),
        r"frames\[0\].T_base_camera.*rigid",
        False,
    ),
    "bad timestamp": (
        lambda p: _edit_manifest(p, lambda d: d["frames"][2].update(timestamp="noon")),
        r"frames\[2\].timestamp",
        False,
    ),
    "truncated color png": (
        lambda p: (p / "color" / "000000.png").write_bytes((p / "color" / "000000.png").read_bytes()[:100]),
        r"frames\[0\].color.*not a readable PNG",
        True,
    ),
    "8-bit depth png": (
        lambda p: cv2.imwrite(str(p / "depth" / "000000.png"), np.zeros((240, 320), np.uint8)),
        r"frames\[0\].depth.*16-bit",
        True,
    ),
    "wrong image size": (
        lambda p: cv2.imwrite(str(p / "depth" / "000000.png"), np.zeros((24, 32), np.uint16)),
        r"frames\[0\].depth.*32x24.*320x240",
        True,
    ),
}


@pytest.mark.parametrize("case", list(CORRUPTIONS))
def test_corrupted_recording_gives_an_error_naming_file_and_field(recording, case):
    corrupt, pattern, on_read = CORRUPTIONS[case]
    corrupt(recording)
    with pytest.raises(RecordingFormatError, match=pattern):
        src = RecordingSource(recording)
        if on_read:
            src.frame(0)
        pytest.fail("no error")


def test_missing_recording_directory(tmp_path):
    with pytest.raises(RecordingFormatError, match="no such recording directory"):
        RecordingSource(tmp_path / "nope")


def test_no_realsense_connected_is_a_clear_camera_error():
    import open3d as o3d

    if o3d.t.io.RealSenseSensor.enumerate_devices():
        pytest.skip("a RealSense camera is connected")
    with pytest.raises(CameraNotFoundError, match="no RealSense camera found.*USB"):
        RealSenseSource()


def test_bag_source_rejects_missing_and_corrupted_bags(tmp_path):
    with pytest.raises(RecordingFormatError, match="no such bag file"):
        BagSource(tmp_path / "x.bag")
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"not a rosbag")
    with pytest.raises(RecordingFormatError, match="cannot open"):
        BagSource(bad)


def test_extrinsics_file_hook_uses_calibration_lazily(monkeypatch, tmp_path):
    T = np.eye(4)
    T[:3, 3] = (1.0, 0.0, 0.5)
    K = types.SimpleNamespace(fx=500.0, fy=501.0, cx=320.0, cy=240.0, width=640, height=480, distortion=())

    class FakeExtrinsics:  # the calibration package's interface: camera_in_base(T_base_flange)
        intrinsics = K

        def camera_in_base(self, T_base_flange=None):
            return T if T_base_flange is None else T_base_flange @ T

    fake = types.ModuleType("calibration.extrinsics")
    fake.load_extrinsics = lambda path: FakeExtrinsics()
    monkeypatch.setitem(sys.modules, "calibration.extrinsics", fake)
    assert np.array_equal(load_T_base_camera(tmp_path / "ext.json"), T)
    Tf = np.eye(4)
    Tf[:3, 3] = (0.0, 0.2, 0.0)
    assert np.allclose(load_T_base_camera(tmp_path / "ext.json", T_base_flange=Tf)[:3, 3], (1.0, 0.2, 0.5))
    assert load_intrinsics(tmp_path / "ext.json") == Intrinsics(500.0, 501.0, 320.0, 240.0, 640, 480)
    monkeypatch.setitem(sys.modules, "calibration.extrinsics", None)
    with pytest.raises(FrameError, match="calibration.extrinsics is not available"):
        load_T_base_camera(tmp_path / "ext.json")


def test_frame_validation_names_the_bad_field():
    K = Intrinsics.from_fov(8, 6, 60.0)
    with pytest.raises(FrameError, match="frame depth: expected shape"):
        Frame(np.zeros((6, 8, 3), np.uint8), np.zeros((5, 8), np.float32), K)
    with pytest.raises(FrameError, match="frame color"):
        Frame(np.zeros((6, 8), np.uint8), np.zeros((6, 8), np.float32), K)
    with pytest.raises(FrameError, match="uint16"):
        Frame(np.zeros((6, 8, 3), np.uint8), np.zeros((6, 8), np.uint16), K)
    with pytest.raises(FrameError, match="T_base_camera: not a rigid"):
        Frame(np.zeros((6, 8, 3), np.uint8), np.zeros((6, 8), np.float32), K, T_base_camera=np.diag([1, 1, 2, 1.0]))
    with pytest.raises(FrameError, match="focal"):
        Intrinsics(0, 1, 0, 0, 8, 6)


def test_scene_from_a_recording_matches_the_scene_from_the_live_frame(recording, frames):
    from perception.decomposition import DecompositionOptions
    from perception.reconstruction import ReconstructionOptions
    from perception.scene_builder import SceneBuildOptions, build_scene

    opts = SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
    )
    live = build_scene(frames[0], opts).scene
    replay = build_scene(RecordingSource(recording).frame(0), opts).scene
    assert [o.label for o in replay.objects] == [o.label for o in live.objects] and len(live.objects) == 5
    dp = np.linalg.norm(replay.arrangement().positions - live.arrangement().positions, axis=1)
    # 0.1 mm depth steps are far below the sensor noise; a fit may flip a hull vertex, no more
    assert np.median(dp) < 2e-4 and dp.max() < 0.005, dp


def test_frames_without_ground_truth_give_unknown_labels_and_the_default_density(frames):
    from perception.decomposition import DecompositionOptions
    from perception.reconstruction import DEFAULT_DENSITY, ReconstructionOptions
    from perception.scene_builder import SceneBuildOptions, build_scene

    f = frames[0]
    real = Frame(f.color, f.depth, f.intrinsics, f.timestamp, f.T_base_camera)
    r = build_scene(
        real,
        SceneBuildOptions(
            progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
        ),
    )
    assert len(r.scene.objects) == 5
    assert all(o.label == "unknown" for o in r.scene.objects)
    assert [o.name for o in r.scene.objects] == [f"unknown_{i}" for i in range(5)]
    for o, rec in zip(r.scene.objects, r.objects):
        assert o.mass == pytest.approx(DEFAULT_DENSITY * rec.volume)


def test_object_crop_and_color_show_the_object(frames):
    from perception.decomposition import DecompositionOptions
    from perception.reconstruction import ReconstructionOptions
    from perception.scene_builder import SceneBuildOptions, build_scene

    truth = tabletop(4, 5, gap=0.03)
    r = build_scene(
        frames[0],
        SceneBuildOptions(
            progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
        ),
    )
    for o, s in zip(r.scene.objects, r.segments):
        t = truth.objects[s.instance]
        ys, xs = np.nonzero(frames[0].instance_ids == s.instance)
        # the crop is the object's pixel bounding box plus padding
        assert abs(o.crop.shape[0] - (np.ptp(ys) + 1 + 8)) <= 10 and abs(o.crop.shape[1] - (np.ptp(xs) + 1 + 8)) <= 10
        # mean color has the hue of the true rgba (shading only scales it)
        c, want = np.array(o.rgba[:3]), np.array(t.rgba[:3])
        assert np.dot(c / np.linalg.norm(c), want / np.linalg.norm(want)) > 0.97, (t.label, c, want)
