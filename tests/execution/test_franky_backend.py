"""FrankyBackend against franky-sim over loopback (both from the test extra), and its pure parts.

One franky-sim server (a subprocess on a free 127.x.y.z address, execution.franky_sim) serves the
module's tests; they are skipped where franky or franky-sim is not installed. franky-sim has
no objects and estimates no external force, so the contact stop is triggered by the backend's
``stop_after_s`` hook: the same franky reaction and stop motion with a time condition.
"""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from casco_robot.errors import ConfigError, TrajectoryError
from casco_robot.robot import TAU_MAX
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement
from casco_robot.timing import time_edge
from execution import franky_sim
from execution.backend import BackendError, RobotBackend
from execution.franky_backend import (
    FrankyBackend,
    FrankyOptions,
    FrankyUnavailable,
    edge_limits,
    robot_model_of,
    ruckig_commands,
)
from execution.reflexes import TORQUE_FRACTION, collision_thresholds

EMPTY = Arrangement(np.zeros((0, 3)), np.zeros((0, 4)))


# ----------------------------------------------------------------------------- pure


def test_reflex_thresholds_come_from_one_force_and_keep_joint_torque_detection_on():
    low = collision_thresholds(30.0)
    assert low.upper_force[:3] == (30.0, 30.0, 30.0) and low.upper_force[3:] == pytest.approx((3.0, 3.0, 3.0))
    # a 30 N push on the longest lever of each joint, below every torque limit
    assert all(0 < t < lim for t, lim in zip(low.upper_torque, TAU_MAX))
    assert low.upper_torque[0] == pytest.approx(30.0 * 0.95)
    high = collision_thresholds(150.0)
    # a force whose lever torque would exceed the joint: capped below the torque limit, never at it
    assert all(t <= TORQUE_FRACTION * lim < lim for t, lim in zip(high.upper_torque, TAU_MAX))
    assert high.lower_torque == high.upper_torque and high.lower_force == high.upper_force
    with pytest.raises(ConfigError, match="reflex force must be a finite number of newtons > 0"):
        collision_thresholds(0.0)


def test_franky_planner_under_the_edge_limits_reproduces_the_time_law():
    """franky's JointWaypointMotion is Ruckig with time synchronisation from the commanded state; under
    edge_limits every joint's time-optimal profile is the edge's s(t), so the commands are the law."""
    from casco_robot.robot import Q_HOME, Q_MAX, Q_MIN
    from casco_robot.timing import Limits

    rng = np.random.default_rng(3)
    worst_law, worst_naive, off_segment = 0.0, 0.0, 0.0
    for k in range(12):
        q0 = np.clip(Q_HOME + rng.uniform(-0.5, 0.5, 7), Q_MIN + 0.05, Q_MAX - 0.05)
        q1 = np.clip(q0 + rng.uniform(-0.6, 0.6, 7), Q_MIN + 0.05, Q_MAX - 0.05)
        if k % 3 == 0:
            q1[k % 7] = q0[k % 7]  # a joint that does not move
        law = time_edge(q0, q1, 0.5)
        commands = ruckig_commands(q0, q1, edge_limits(law, q0))
        t = (np.arange(len(commands)) + 1) / 1000.0  # command k is the state after k + 1 cycles
        assert abs(len(commands) / 1000.0 - law.duration) < 1e-3
        worst_law = max(worst_law, float(np.abs(commands - law.sample(t)[0]).max()))
        # franky's own limits times a speed factor: per-joint time-optimal profiles, off the segment
        lim = Limits.panda(0.5)
        naive = ruckig_commands(q0, q1, (lim.velocity, lim.acceleration, lim.jerk))
        n = min(len(naive), len(commands))
        worst_naive = max(worst_naive, float(np.abs(naive[:n] - law.sample(t[:n])[0]).max()))
        s = np.clip((naive - q0) @ (q1 - q0) / ((q1 - q0) @ (q1 - q0)), 0.0, 1.0)
        off_segment = max(off_segment, float(np.abs(naive - (q0 + np.outer(s, q1 - q0))).max()))
    assert worst_law < 1e-9
    assert worst_naive > 1e-2 and off_segment > 1e-2


def test_robot_model_is_read_from_the_served_urdf():
    assert robot_model_of('<?xml version="1.0" ?>\n<robot name="fr3">\n<joint name="fr3_joint1"/>') == "fr3"
    assert robot_model_of("<robot name='panda'><joint name=\"panda_joint1\"/></robot>") == "panda"
    assert robot_model_of('<robot name="arm"><joint name="panda_joint1" type="revolute"/></robot>') == "panda"
    assert robot_model_of('<robot name="ur5"/>') is None


def test_options_are_checked_and_a_missing_franky_says_how_to_install(monkeypatch):
    with pytest.raises(ConfigError, match="RobotSettings.model must be one of"):
        FrankyOptions(robot=RobotSettings(model="fr4"))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="RobotSettings.force_limit must be a force > 0 N"):
        FrankyOptions(robot=RobotSettings(force_limit=-5.0))
    with pytest.raises(ConfigError, match="reflex_margin must be >= 1"):
        FrankyOptions(reflex_margin=0.5).validate()
    monkeypatch.setitem(sys.modules, "franky", None)
    with pytest.raises(FrankyUnavailable, match=r"franky is not installed: pip install 'casco-robot\[franka\]'"):
        FrankyBackend("127.0.0.1")


# ----------------------------------------------------------------------------- franky-sim

needs_sim = pytest.mark.skipif(
    not franky_sim.available(), reason="franky-control or franky-sim is not installed (test extra)"
)


@pytest.fixture
def sim():
    """A franky-sim server of the test's own: it serves one client at a time, and a failed test's
    backend (kept alive by its traceback) would hold a shared one, so every later connection hung."""
    with franky_sim.FrankySim(max_seconds=300.0) as s:
        yield s


def backend(sim, **options) -> FrankyBackend:
    # short waits: franky-sim's estimated derivatives and its PD plant take ~1 s to come to rest
    defaults = dict(
        robot=RobotSettings(model="fr3"),  # franky-sim serves an FR3
        realtime="ignore",
        record_cycles=True,
        final_tolerance=0.03,
        rest_timeout=0.2,
        settle_tolerance=3e-3,
        settle_timeout=10.0,  # wall time: a loaded machine runs franky-sim at a fraction of real time
    )
    return FrankyBackend(sim.address, FrankyOptions(**(defaults | options)))


def commanded(fb: FrankyBackend) -> np.ndarray:
    return np.array(fb.robot.state.q_d, dtype=float)


@needs_sim
def test_follows_a_timed_edge_on_franky_sim_and_comes_back(sim):
    fb = backend(sim)
    assert isinstance(fb, RobotBackend) and fb.model == "fr3" and fb.connect_time > 0.0  # timed in bench_franka
    q0 = commanded(fb)
    target = q0 + np.array([0.15, -0.1, 0.1, 0.1, -0.1, 0.1, 0.2])
    edge = time_edge(q0, target, 0.5)
    fb.follow(edge)
    assert np.abs(fb.read_joints() - target).max() < 0.03
    c = fb.last_cycles
    # one control call per robot cycle the loop saw, over at least the law's duration
    assert c.cycles + c.missed >= int(edge.duration * 1000) and c.robot_time >= edge.duration - 1e-9
    # franky's own command stream: at most a 1.5 mrad step per cycle without gaps
    if c.missed == 0:
        assert c.max_step < 1.5e-3 and c.max_deviation < 2e-3
    assert fb.executed == 1 and fb.faulted is None


@needs_sim
def test_refuses_a_trajectory_outside_the_fr3_limits_before_moving(sim):
    fb = backend(sim)
    q0 = commanded(fb)
    low_wrist = q0.copy()
    low_wrist[5] = 0.3  # inside the Panda's joint 6 range, below the FR3's 0.5445 rad
    with pytest.raises(TrajectoryError, match=r"FR3's limits: position \(joints \[6\]\)"):
        fb.follow(time_edge(q0, low_wrist, 0.5))
    fast = q0 + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(TrajectoryError, match="FR3's limits: acceleration"):  # 15 rad/s² on joint 1, the FR3 has 10
        fb.follow(time_edge(q0, fast, 1.0))
    assert fb.executed == 0 and np.abs(commanded(fb) - q0).max() < 1e-9


@needs_sim
def test_a_robot_of_another_model_is_refused(sim):
    with pytest.raises(FrankyUnavailable, match="is a fr3, the configuration says panda"):
        backend(sim, robot=RobotSettings(model="panda"))


@needs_sim
def test_stop_reaction_is_a_fault_until_recovered_and_the_executor_replans_around_the_edge(sim):
    from execution.executor import Executor, ExecutorOptions, Plan

    # The stop fires in the edge's cruise phase. franky's stop motion starts from the commanded state the
    # robot reports; franky-sim's is a filtered estimate, and after missed cycles on a loaded machine Ruckig
    # may refuse it: libfranka then cancels the motion ("Move command preempted"), an abrupt stop that is
    # a fault all the same. Either way the arm stops short of the edge's end.
    fb = backend(sim, stop_after_s=0.25)
    q = commanded(fb)
    joint1 = np.eye(7)[0]
    with pytest.raises(BackendError, match=r"contact force above 100 N 0.25\d s into the edge|Move command preempted"):
        fb.follow(time_edge(q, q + 0.7 * joint1, 0.8))
    s = (fb.read_joints() - q)[0] / 0.7
    assert 0.2 < s < 0.9  # stopped along the edge, short of its end
    with pytest.raises(BackendError, match="fault state"):
        fb.follow(time_edge(commanded(fb), q, 0.8))
    fb.recover()
    assert fb.faulted is None and fb.recoveries == 1

    # the executor from where the arm stopped: the stop on 1->2 is recovered, the arm backs off to 1
    # and goes around through 3
    q = commanded(fb)
    configs = np.array([q, q - 0.4 * joint1, q - 1.1 * joint1, q - 0.75 * joint1 + 0.1 * np.eye(7)[1]])
    calls = []

    def replan(vertex, observed, paid, **extra):
        calls.append((vertex, extra))
        return Plan([vertex, 3, 2], configs, [observed] * 2, [0, 0], [0, 0])

    def follow(trajectory, inner=fb.follow):
        fb.options.stop_after_s = 0.25 if fb.follow_calls == 2 else None  # the plan's second edge
        inner(trajectory)

    fb.follow = follow  # type: ignore[method-assign]
    fb.follow_calls = 1
    opts = ExecutorOptions(robot=RobotSettings(speed_factor=0.8), start_tolerance=0.03)
    report = Executor(fb, [], options=opts).run(Plan([0, 1, 2], configs, [EMPTY] * 2, [0, 0], [0, 0]), replan, EMPTY)
    assert report.status == "reached_goal", report.error
    assert len(report.recoveries) == 1, [(r.edge, r.fault) for r in report.recoveries]
    (rc,) = report.recoveries
    assert rc.edge == (1, 2) and ("contact force" in rc.fault or "preempted" in rc.fault) and rc.back_off > 0.05
    assert calls == [(1, {"blocked": ((1, 2),)})]
    assert [e.edge for e in report.edges] == [(0, 1), (1, 2), (1, 3), (3, 2)]
    assert np.abs(fb.read_joints() - configs[2]).max() < 0.03


@needs_sim
def test_robot_franka_drives_franky_by_default_with_the_planners_one_robot_section(sim):
    """``--robot franka``'s factory: franky unless [franka] backend = "pylibfranka", reading the planner's
    robot section (the FR3 model, the force limit behind its stop and its reflex)."""
    from casco_app.pipeline import franka_factory
    from execution.franka_backend import FrankaBackend, FrankaOptions
    from planning.planner import PlannerOptions
    from planning.rollout import RolloutOptions
    from tests.execution import fake_pylibfranka

    robot = RobotSettings(model="fr3", force_limit=80.0)
    planner = PlannerOptions(rollout=RolloutOptions(robot=robot))
    make = franka_factory(sim.address, planner, FrankaOptions(), franky=FrankyOptions(realtime="ignore"))
    fb = make(None)  # type: ignore[arg-type]
    assert isinstance(fb, FrankyBackend) and fb.options.robot is robot and fb.model == "fr3"
    assert fb.thresholds == collision_thresholds(fb.options.reflex_margin * 80.0)
    arm = fake_pylibfranka.FakeArm(np.array(commanded(fb)))
    py = franka_factory(
        "robot",
        planner,
        FrankaOptions(backend="pylibfranka", realtime="ignore"),
        module=fake_pylibfranka.make_module({"robot": arm}),
    )(None)  # type: ignore[arg-type]
    assert isinstance(py, FrankaBackend) and py.options.robot is robot
    assert arm.collision_thresholds[3][:3] == [80.0] * 3  # upper force thresholds at the same limit


@needs_sim
def test_a_user_stop_ends_the_run_without_recovery_until_the_operator_releases_it():
    """franky-sim presses the user stop 0.2 s (robot time) into the first motion and releases it 1 s later,
    as the robot answers: the motion aborts, recovery and new motions are refused while it is pressed."""
    from execution.backend import UserStopped
    from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan

    with franky_sim.FrankySim(max_seconds=300.0, user_stop_after=0.2, user_stop_hold=1.0) as s:
        fb = backend(s)
        q = commanded(fb)
        joint1 = np.eye(7)[0]
        configs = np.array([q, q + 0.5 * joint1, q + 0.8 * joint1])
        replans = []

        def replan(vertex, observed, paid, **extra):
            replans.append(vertex)
            return None

        opts = ExecutorOptions(robot=RobotSettings(speed_factor=0.3), start_tolerance=0.03)
        with pytest.raises(ExecutionError, match="user stop was pressed.*never recovered automatically") as err:
            Executor(fb, [], options=opts).run(Plan([0, 1, 2], configs, [EMPTY] * 2, [0, 0], [0, 0]), replan, EMPTY)
        report = err.value.report
        assert report.status == "user_stop" and report.recoveries == [] and replans == []
        assert fb.recoveries == 0 and fb.user_stopped()
        moved = (fb.read_joints() - q)[0]
        assert 0.0 < moved < 0.45  # stopped on the first edge
        with pytest.raises(UserStopped, match="user stop .* is pressed: release it"):
            fb.recover()
        deadline = time.monotonic() + 30.0  # robot time runs behind the wall clock on a loaded machine
        while fb.user_stopped() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not fb.user_stopped()
        fb.reset()  # the operator's reset after releasing it
        assert fb.faulted is None and fb.recoveries == 1
        here = commanded(fb)
        fb.follow(time_edge(here, q, 0.3))
        assert np.abs(fb.read_joints() - q).max() < 0.03
