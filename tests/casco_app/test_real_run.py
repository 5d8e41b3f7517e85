"""`run --camera` on the command line: what executes the plan, and the question before a real arm moves.

No camera or robot here: the RealSense source and the pipeline are replaced by stand-ins that record
what the command handed them (the pipeline's stand-in then stops the command with an error).
"""

from __future__ import annotations

import pytest

from casco_app import cli
from casco_robot.errors import CascoError


class Stop(CascoError):
    pass


class FakeSource:
    def __init__(self, **kwargs):
        self.kwargs = kwargs

    def read(self):
        return None

    def close(self):
        pass


@pytest.fixture
def captured(monkeypatch):
    seen = {"cameras": 0}

    def require():
        seen["cameras"] += 1
        return ["fake camera"]

    def pipeline(source, make_backend, options, log):
        seen.update(source=source, make_backend=make_backend, options=options)
        raise Stop("stand-in pipeline")

    monkeypatch.setattr(cli, "require_realsense", require)
    monkeypatch.setattr(cli, "RealSenseSource", FakeSource)
    monkeypatch.setattr(cli, "run_pipeline", pipeline)
    monkeypatch.setattr(cli, "_stdin_is_terminal", lambda: False, raising=False)
    monkeypatch.setattr(cli, "require_realtime", lambda backend, realtime: None)  # a real-time host
    return seen


CAMERA = ["run", "--camera", "--calibration", "extrinsics.json", "--rerun", "off"]


def test_run_camera_without_a_robot_plans_only_and_says_so_in_one_line(captured, capsys):
    assert cli.main(CAMERA) == 2  # the stand-in pipeline's error
    out = capsys.readouterr().out.strip().splitlines()
    assert captured["make_backend"] is None  # nothing executes: the camera watches the real table
    assert captured["options"].observer is None
    assert len(out) == 1 and "planning only" in out[0] and "--robot franka" in out[0]


def test_run_camera_with_the_simulated_robot_is_observed_in_simulation_not_by_the_camera(captured, capsys):
    assert cli.main([*CAMERA, "--robot", "sim"]) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert captured["make_backend"] is not None and captured["options"].observer is None
    assert len(out) == 1 and "perceived scene" in out[0]


def test_the_real_robot_without_a_terminal_or_yes_is_refused_before_the_camera_opens(captured, capsys):
    rc = cli.main([*CAMERA, "--robot", "franka", "--robot-ip", "172.16.0.2", "--force-limit", "100"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "stdin is not a terminal" in err and "--yes" in err
    assert captured["cameras"] == 0 and "make_backend" not in captured


def test_the_real_robot_with_yes_executes_observed_by_the_camera_and_confirms_without_asking(
    captured, capsys, monkeypatch
):
    assert cli.main([*CAMERA, "--robot", "franka", "--robot-ip", "172.16.0.2", "--force-limit", "100", "--yes"]) == 2
    opt = captured["options"]
    assert captured["make_backend"] is not None and opt.observer is not None and opt.confirm is not None
    # the planner's force limit reads the force at the hand, the quantity the robot stops on
    assert opt.planner.rollout.force_measure == "hand" and opt.planner.rollout.robot is opt.robot
    monkeypatch.setattr("builtins.input", lambda prompt="": pytest.fail("--yes must not ask"))
    assert opt.confirm("motion plan: 2 edges") is True
    assert "motion plan: 2 edges" in capsys.readouterr().out
    # planning only needs no confirmation and no terminal
    assert (
        cli.main([*CAMERA, "--robot", "franka", "--robot-ip", "172.16.0.2", "--force-limit", "100", "--plan-only"]) == 2
    )
    assert captured["make_backend"] is None


@pytest.mark.parametrize("answer, moves", [("yes", True), ("y", True), ("", False), ("no", False), (EOFError, False)])
def test_the_terminal_question_moves_only_on_yes(answer, moves, monkeypatch, capsys):
    def ask(prompt=""):
        assert "Type 'yes'" in prompt
        if answer is EOFError:
            raise EOFError
        return answer

    monkeypatch.setattr("builtins.input", ask)
    assert cli._terminal_confirmation(False)("motion plan: 3 edges") is moves
    assert "motion plan: 3 edges" in capsys.readouterr().out


def test_a_host_without_a_real_time_kernel_is_refused_before_the_camera_opens(captured, capsys, monkeypatch, tmp_path):
    from execution import preflight

    flag = tmp_path / "realtime"  # what a stock kernel has: no /sys/kernel/realtime
    monkeypatch.setattr(
        cli, "require_realtime", lambda backend, realtime: preflight.require_realtime(backend, realtime, flag=flag)
    )
    rc = cli.main([*CAMERA, "--robot", "franka", "--robot-ip", "172.16.0.2", "--force-limit", "100", "--yes"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert 'franky backend, [franky] realtime = "enforce"' in err and "is missing" in err and "PREEMPT_RT" in err
    assert captured["cameras"] == 0 and "make_backend" not in captured


def test_realtime_problems_name_the_kernel_and_the_priority_limit(tmp_path):
    from execution.preflight import realtime_problems, require_realtime

    rt = tmp_path / "realtime"
    rt.write_text("1\n")
    assert realtime_problems(rt, rtprio=99, euid=1000) == []
    assert realtime_problems(rt, rtprio=0, euid=0) == []  # root may take any priority
    (prio,) = realtime_problems(rt, rtprio=0, euid=1000)
    assert "ulimit -r is 0" in prio and "rtprio 99" in prio
    rt.write_text("0\n")
    kernel, prio = realtime_problems(rt, rtprio=0, euid=1000)
    assert "reads '0'" in kernel
    require_realtime("franky", "ignore", flag=tmp_path / "none")  # a simulator: not checked
    with pytest.raises(CascoError, match=r"\[franka\] realtime"):
        require_realtime("pylibfranka", "enforce", flag=tmp_path / "none", rtprio=99, euid=1000)
