"""`run --camera` with an eye-in-hand calibration (a wrist camera): the camera's pose follows the arm's
joints, so the run needs the real robot to read them, and reads them from the robot that executes.

No camera or robot here: the RealSense source, the Franka's factory and the pipeline are stand-ins.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration.extrinsics import Extrinsics, save_extrinsics
from calibration.synthetic import SyntheticRig
from casco_app import cli
from casco_robot.errors import CascoError
from casco_robot.robot import Q_HOME


class Stop(CascoError):
    pass


@pytest.fixture
def wrist_json(tmp_path):
    rig = SyntheticRig.default("eye-in-hand")
    return str(
        save_extrinsics(tmp_path / "wrist.json", Extrinsics("eye-in-hand", rig.T_camera, rig.intrinsics, "PARK"))
    )


@pytest.fixture
def captured(monkeypatch):
    seen: dict = {"sources": [], "connections": 0}

    class FakeSource:
        def __init__(self, **kwargs):
            seen["sources"].append(kwargs)

        def read(self):
            return None

        def close(self):
            pass

    class FakeArm:
        def read_joints(self):
            return Q_HOME.copy()

    def factory(address, planner, options=None, franky=None):
        def make(scene):
            seen["connections"] += 1
            return FakeArm()

        return make

    def pipeline(source, make_backend, options, log):
        seen.update(source=source, make_backend=make_backend, options=options)
        raise Stop("stand-in pipeline")

    monkeypatch.setattr(cli, "require_realsense", lambda: ["fake camera"])
    monkeypatch.setattr(cli, "RealSenseSource", FakeSource)
    monkeypatch.setattr(cli, "franka_factory", factory)
    monkeypatch.setattr(cli, "run_pipeline", pipeline)
    monkeypatch.setattr(cli, "_stdin_is_terminal", lambda: False, raising=False)
    monkeypatch.setattr(cli, "require_realtime", lambda backend, realtime: None)
    return seen


@pytest.mark.parametrize("robot", [[], ["--robot", "sim"], ["--robot", "franka", "--plan-only"]])
def test_a_wrist_camera_without_the_real_robot_is_refused_before_the_camera_opens(wrist_json, captured, capsys, robot):
    rc = cli.main(["run", "--camera", "--calibration", wrist_json, "--rerun", "off", *robot])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "an eye-in-hand camera needs the arm's joints" in err
    assert "--robot franka --robot-ip ADDRESS" in err and "run --recording" in err
    assert captured["sources"] == []  # the camera was not opened


def test_a_wrist_camera_reads_the_joints_of_the_robot_that_executes(wrist_json, captured):
    args = ["run", "--camera", "--calibration", wrist_json, "--rerun", "off", "--robot", "franka"]
    args += ["--robot-ip", "172.16.0.2", "--force-limit", "100", "--yes"]
    assert cli.main(args) == 2  # the stand-in pipeline's error
    (kw,) = captured["sources"]
    joints = kw["joints"]
    assert captured["connections"] == 0  # connected at the first frame, not before
    np.testing.assert_allclose(joints(), Q_HOME)
    backend = captured["make_backend"](None)
    assert backend is joints.backend() and captured["connections"] == 1  # one connection for both
    assert captured["options"].observer is not None  # the camera tracks the objects after each edge


def test_a_fixed_camera_gets_no_joint_reader(tmp_path, captured):
    rig = SyntheticRig.default("eye-to-hand")
    path = save_extrinsics(tmp_path / "fixed.json", Extrinsics("eye-to-hand", rig.T_camera, rig.intrinsics, "PARK"))
    assert cli.main(["run", "--camera", "--calibration", str(path), "--rerun", "off"]) == 2
    assert captured["sources"][0]["joints"] is None


def test_recording_a_wrist_camera_needs_the_robot_to_read_its_joints(wrist_json, captured, capsys, tmp_path):
    rc = cli.main(["record", "--calibration", wrist_json, "--out", str(tmp_path / "rec")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "an eye-in-hand camera needs the arm's joints" in err and "--robot-ip ADDRESS" in err
    assert captured["sources"] == []
    assert (
        cli.main(["record", "--calibration", wrist_json, "--out", str(tmp_path / "rec2"), "--robot-ip", "1.2.3.4"]) == 0
    )
    (kw,) = captured["sources"]
    np.testing.assert_allclose(kw["joints"](), Q_HOME)  # the Franka's joints, read at each frame


def test_a_wrist_camera_recording_replays_with_run_recording_and_no_robot(tmp_path, capsys):
    import json

    from calibration.intrinsics import Intrinsics as CalibIntrinsics
    from casco_robot.scenarios import tabletop_instance
    from perception.frames import load_camera_mount, load_intrinsics
    from perception.simcamera import SimulatedCamera
    from perception.sources import Recorder

    rig = SyntheticRig.default("eye-in-hand", intrinsics=CalibIntrinsics(640, 480, 460.0, 459.0, 320.6, 239.1))
    path = save_extrinsics(tmp_path / "wrist.json", Extrinsics("eye-in-hand", rig.T_camera, rig.intrinsics, "PARK"))
    q = Q_HOME + np.array([0.0, 0.5, 0.0, 0.5, 0.0, 0.0, 0.0])  # the wrist camera 60 cm above the table
    camera = SimulatedCamera(intrinsics=load_intrinsics(path), T_base_camera=load_camera_mount(path).pose(q), seed=1)
    frame = camera.render(tabletop_instance(0, 4), arm_q=q)
    frame.joints = q
    with Recorder(tmp_path / "rec") as rec:
        rec.write(frame)
    (entry,) = json.loads((tmp_path / "rec" / "recording.json").read_text())["frames"]
    np.testing.assert_allclose(entry["joints"], q)  # the recording keeps the joints the frame was taken at

    rc = cli.main(
        ["run", "--recording", str(tmp_path / "rec"), "--plan-only", "--rerun", "off", "--target-label", "mug"]
    )
    out = capsys.readouterr().out
    assert rc == 0 and "plan: optimal" in out
    assert all(label in out for label in ("mug", "food can", "medicine bottle", "plastic cup"))
