"""A wrist (eye-in-hand) camera: each frame's pose is FK(joints at the capture) @ T_flange_camera.

End to end: a synthetic eye-in-hand calibration written as an extrinsics file, a simulated wrist-camera
frame rendered from the pose that file and the arm's joints give, recorded with its joints and replayed
offline, perceived at the true poses with the arm's own points masked where the arm was.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration.calibrate import calibrate_views
from calibration.extrinsics import save_extrinsics
from calibration.intrinsics import Intrinsics as CalibIntrinsics
from calibration.synthetic import SyntheticRig, synthetic_views
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.scenarios import tabletop_instance
from perception.camera_checks import CameraError
from perception.evaluation import match_objects
from perception.frames import FrameError, load_camera_mount, load_intrinsics
from perception.scene_builder import SceneBuildOptions, build_scene
from perception.simcamera import SimulatedCamera
from perception.sources import RealSenseSource, Recorder, RecordingSource
from tests.perception.fake_realsense import FakeCamera, make_io

# the hand 60 cm above the front of the table, the wrist camera looking straight down at it
Q_LOOK = tuple((Q_HOME + np.array([0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0])).tolist())


@pytest.fixture(scope="module")
def wrist_json(tmp_path_factory):
    """An eye-in-hand extrinsics file from a synthetic hand-eye calibration (rendered board views)."""
    rig = SyntheticRig.default("eye-in-hand", intrinsics=CalibIntrinsics(640, 480, 460.0, 459.0, 320.6, 239.1))
    views = synthetic_views(rig, 12, np.random.default_rng(0))
    result = calibrate_views(views, rig.setup, board=rig.spec, intrinsics=rig.intrinsics)
    path = save_extrinsics(tmp_path_factory.mktemp("cal") / "wrist.json", result.to_extrinsics())
    return path, rig.T_camera


def test_the_wrist_camera_pose_is_the_flange_pose_at_the_joints_times_the_calibration(wrist_json):
    path, T_flange_camera = wrist_json
    mount = load_camera_mount(path)
    assert mount.on_flange
    np.testing.assert_allclose(mount.T[:3, 3], T_flange_camera[:3, 3], atol=0.002)  # the calibration: 2 mm
    T = mount.pose(Q_LOOK)
    np.testing.assert_allclose(T, default_robot().flange_pose(np.asarray(Q_LOOK)) @ mount.T, atol=1e-12)
    assert T[2, 3] > 0.5 and T[2, 2] < -0.99  # 50+ cm above the table, looking down
    with pytest.raises(FrameError, match="eye-in-hand camera needs the arm's joints"):
        mount.pose(None)


def test_a_wrist_camera_recording_replays_offline_and_perceives_the_objects_at_their_true_poses(wrist_json, tmp_path):
    path, _ = wrist_json
    true_scene = tabletop_instance(0, 4)
    q = np.asarray(Q_LOOK)
    camera = SimulatedCamera(intrinsics=load_intrinsics(path), T_base_camera=load_camera_mount(path).pose(q), seed=1)
    frame = camera.render(true_scene, arm_q=q)  # the gripper hangs in view below the camera
    frame.joints = q
    with Recorder(tmp_path / "rec") as rec:
        rec.write(frame)
    replay = RecordingSource(tmp_path / "rec").frame(0)
    np.testing.assert_allclose(replay.joints, q)
    np.testing.assert_allclose(replay.T_base_camera, frame.T_base_camera)

    built = build_scene([replay], SceneBuildOptions(progress=False)).scene  # masked at the frame's joints
    match = match_objects(built, true_scene)
    assert len(built.objects) == len(true_scene.objects)
    assert sorted(match.tolist()) == list(range(len(true_scene.objects)))
    for i, j in enumerate(match):
        p, t = np.asarray(built.objects[i].pose.position), np.asarray(true_scene.objects[j].pose.position)
        assert np.linalg.norm(p[:2] - t[:2]) < 0.01, (built.objects[i].name, p, t)


def test_a_live_wrist_camera_reads_the_joints_at_each_capture(wrist_json):
    path, _ = wrist_json
    cam = FakeCamera(width=640, height=480, fx=460.0, fy=459.0, cx=320.6, cy=239.1)
    readings = [np.asarray(Q_HOME), np.asarray(Q_LOOK)]
    src = RealSenseSource(extrinsics_path=path, io=make_io(cam), joints=lambda: readings.pop(0))
    mount = load_camera_mount(path)
    for q in (Q_HOME, Q_LOOK):
        f = src.read()
        assert f is not None
        np.testing.assert_allclose(f.joints, q)
        np.testing.assert_allclose(f.T_base_camera, mount.pose(q), atol=1e-12)
    src.close()


def test_a_wrist_camera_without_the_arms_joints_is_refused(wrist_json):
    path, _ = wrist_json
    cam = FakeCamera(width=640, height=480, fx=460.0, fy=459.0, cx=320.6, cy=239.1)
    with pytest.raises(CameraError, match="eye-in-hand camera needs the arm's joints"):
        RealSenseSource(extrinsics_path=path, io=make_io(cam))


def test_the_arm_is_masked_at_the_joints_its_frame_carries_not_at_the_start_joints():
    from casco_app.cli import demo_world
    from tests.perception.test_scene_builder_arm import Q_OVER_TABLE

    true_scene, camera = demo_world(3, 6)
    frame = camera.render(true_scene, arm_q=np.asarray(Q_OVER_TABLE))  # the hand low over the table
    at_start = build_scene([frame], SceneBuildOptions(progress=False)).scene  # masked at home: the hand stays
    assert len(at_start.objects) > len(true_scene.objects)
    frame.joints = np.asarray(Q_OVER_TABLE)
    built = build_scene([frame], SceneBuildOptions(progress=False)).scene  # q_start is still home
    match = match_objects(built, true_scene)
    assert len(built.objects) == len(true_scene.objects)
    assert sorted(match.tolist()) == list(range(len(true_scene.objects)))


def test_a_recordings_joints_are_optional_and_validated(tmp_path):
    import json

    from perception.sources import RecordingFormatError

    true_scene = tabletop_instance(0, 2)
    frame = SimulatedCamera(intrinsics=load_intrinsics_small(), seed=2).render(true_scene)
    with Recorder(tmp_path / "rec") as rec:
        rec.write(frame)  # a fixed camera, no joints read
    manifest = tmp_path / "rec" / "recording.json"
    doc = json.loads(manifest.read_text())
    assert doc["frames"][0]["joints"] is None
    del doc["frames"][0]["joints"]  # a recording from before the field
    manifest.write_text(json.dumps(doc))
    assert RecordingSource(tmp_path / "rec").frame(0).joints is None
    doc["frames"][0]["joints"] = [0.0, "x", 0.0]
    manifest.write_text(json.dumps(doc))
    with pytest.raises(RecordingFormatError, match=r"frames\[0\]\.joints"):
        RecordingSource(tmp_path / "rec")


def load_intrinsics_small():
    from perception.frames import Intrinsics

    return Intrinsics.from_fov(160, 120, 69.0)
