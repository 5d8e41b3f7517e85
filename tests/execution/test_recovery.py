"""Recovery from a backend fault: recover, back off to the edge's start vertex, replan with the edge blocked.

Two backends: the simulated arm in a true world with a wall the believed scene lacks (the push edge
drives the block into it and the arm trips its tracking-error limit), with the real planner; and
FrankaBackend on the fake pylibfranka, whose reflex (ControlException) stops a motion.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from casco_robot.rerun_log import RerunLog, RerunTarget, read_rrd_entities
from casco_robot.robot import default_robot
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement, Pose, Shape, StaticObstacle
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from execution.franka_backend import FrankaBackend, FrankaOptions
from execution.replanning import PlannerReplanner, execution_plan
from execution.sim_backend import SimulatedBackend
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.rollout import RolloutOptions
from tests.execution import fake_pylibfranka
from tests.execution.helpers import SPEED, make_scene, vertex_configs
from tests.planning.test_search_mujoco import hand_roadmap

EMPTY = Arrangement(np.zeros((0, 3)), np.zeros((0, 4)))


# ----------------------------------------------------------------------------- fake Franka


def franka(q, **fail) -> tuple[FrankaBackend, fake_pylibfranka.FakeArm]:
    arm = fake_pylibfranka.FakeArm(q, **fail)
    fb = FrankaBackend("robot", FrankaOptions(realtime="ignore"), module=fake_pylibfranka.make_module({"robot": arm}))
    return fb, arm


class AroundReplanner:
    """Plan 0-1-2; with edge 1->2 blocked, around it through vertex 3. Records each call's keywords."""

    def __init__(self):
        self.calls = []

    def __call__(self, vertex, observed, paid, **extra):
        self.calls.append((vertex, extra))
        if (vertex, 2) in extra.get("blocked", ()):
            return Plan([vertex, 3, 2], vertex_configs(), [observed] * 2, [0, 0], [0, 0])
        return Plan([vertex, 2], vertex_configs(), [observed], [0], [0])


PLAN = Plan([0, 1, 2], vertex_configs(), [EMPTY, EMPTY], [0, 0], [0, 0])


def test_franka_reflex_is_recovered_backed_off_and_the_blocked_edge_replanned_around():
    q = vertex_configs()
    fb, arm = franka(q[0], fail_after=300, fail_motions={1})  # the reflex 0.3 s into edge 1->2
    replanner = AroundReplanner()
    report = Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
        PLAN, replanner, start_arrangement=EMPTY
    )
    assert report.status == "reached_goal", report.error
    assert arm.recoveries == 1 and arm.stops == 1  # libfranka's automatic error recovery, after the reflex's stop
    assert replanner.calls == [(1, {"blocked": ((1, 2),)})]
    (rc,) = report.recoveries
    assert rc.edge == (1, 2) and "reflex" in rc.fault and rc.back_off > 0.01
    # the back-off (motion 2) went from where the reflex stopped the arm to vertex 1, then around: 1-3-2
    assert arm.motions_started == 5
    end_of_first = arm.finished_flags.index(True)
    assert np.array_equal(rc.stopped_at, arm.written[end_of_first + 300])  # the reflex's last command
    assert [e.edge for e in report.edges] == [(0, 1), (1, 2), (1, 3), (3, 2)] and report.edges[1].fault
    assert report.replans[0].cause == "blocked" and "1->2" in report.replans[0].reason
    assert np.allclose(fb.read_joints(), q[2], atol=1e-9)


def test_franka_back_off_is_recorded_as_a_move_to_the_start_vertex():
    q = vertex_configs()
    fb, arm = franka(q[0], fail_after=300, fail_motions={1})
    n_before = []

    class Spy(AroundReplanner):
        def __call__(self, vertex, observed, paid, **extra):
            n_before.append(np.array(fb.read_joints()))
            return super().__call__(vertex, observed, paid, **extra)

    report = Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
        PLAN, Spy(), start_arrangement=EMPTY
    )
    assert report.status == "reached_goal"
    # when the replan is asked, the arm is back at vertex 1 (the edge's start), not where it stopped
    assert np.allclose(n_before[0], q[1], atol=1e-9)
    assert np.abs(report.recoveries[0].stopped_at - q[1]).max() == pytest.approx(report.recoveries[0].back_off)


def test_franka_refusing_the_back_off_stops_with_an_error_naming_the_edge():
    q = vertex_configs()
    fb, arm = franka(q[0], fail_after=300, fail_motions={1, 2})  # the back-off trips the reflex too
    with pytest.raises(ExecutionError, match=r"fault on edge 1->2 .*could not back off to vertex 1: .*reflex") as err:
        Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
            PLAN, AroundReplanner(), start_arrangement=EMPTY
        )
    assert err.value.report.status == "fault" and arm.recoveries == 1 and arm.motions_started == 3


def test_franka_refusing_recovery_stops_with_an_error():
    q = vertex_configs()
    fb, arm = franka(q[0], fail_after=300, fail_motions={1}, refuse_recovery=True)
    with pytest.raises(ExecutionError, match=r"edge 1->2 .*did not recover: .*safety state"):
        Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
            PLAN, AroundReplanner(), start_arrangement=EMPTY
        )
    assert arm.motions_started == 2


def test_recoveries_are_bounded_then_a_clear_error():
    q = vertex_configs()
    # every edge toward vertex 2 trips the reflex: 1->2, then 3->2 of the plan around it
    fb, arm = franka(q[0], fail_after=300, fail_motions={1, 4})
    with pytest.raises(ExecutionError, match=r"backend failed on edge 3->2 .*the 1 allowed recoveries are used up"):
        Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED), max_recoveries=1)).run(
            PLAN, AroundReplanner(), start_arrangement=EMPTY
        )
    assert arm.recoveries == 1
    # no recoveries allowed: the first reflex ends the run, nothing more is sent
    fb, arm = franka(q[0], fail_after=300, fail_motions={1})
    with pytest.raises(ExecutionError, match=r"backend failed on edge 1->2") as err:
        Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED), max_recoveries=0)).run(
            PLAN, AroundReplanner(), start_arrangement=EMPTY
        )
    assert arm.recoveries == 0 and arm.motions_started == 2 and err.value.report.recoveries == []


# ----------------------------------------------------------------------------- simulated arm, real planner

BLOCK = 0
# around the push: up from the low start (vertex 1) to its top (0), over the block high (4), down to the end's top (3)
DETOUR = (0.5, -0.05, 0.40)


def detour_configs() -> np.ndarray:
    q = vertex_configs()
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, DETOUR
    return np.vstack([q, default_robot().ik(T, seeds=[q[0]])[None]])


def test_sim_arm_blocked_by_what_perception_missed_recovers_and_reaches_the_goal_around_it(tmp_path):
    configs = detour_configs()
    believed = replace(make_scene(), q_start=tuple(configs[1].tolist()))  # the hand starts low, before the block
    # the true world has a wall right behind the block: the push (edge 1->2) jams the block against it
    wall = StaticObstacle("wall", [Shape.box((0.12, 0.01, 0.06))], Pose.of((0.5, 0.055, 0.06)))
    truth = replace(believed, statics=[*believed.statics, wall])
    route_push, route_around = [1, 2, 3], [1, 0, 4, 3]
    roadmap = hand_roadmap(configs, [(0, 1), (1, 2), (2, 3), (0, 4), (4, 3)], 1, 3)
    risks = np.array([0.0, 5.0, 2.0])  # pushing the block is free: the shorter push route is the plan
    opts = PlannerOptions(
        graph="roadmap",
        cache_dir=None,
        rollout=RolloutOptions(robot=RobotSettings(speed_factor=SPEED)),
        search=planner_search_options(heuristic="certain"),
    )
    with Planner(believed, risks, opts, roadmap=roadmap) as planner:
        first = planner.plan()
        assert first.found and first.path == route_push
        sim = SimulatedBackend(truth)
        replanner = PlannerReplanner(planner)
        rrd = tmp_path / "recovery.rrd"
        log = RerunLog(RerunTarget("save", str(rrd)))
        executor = Executor(
            sim,
            risks,
            believed.object_names,
            ExecutorOptions(robot=RobotSettings(speed_factor=SPEED)),
            rerun=log,
            robot=default_robot(),
        )
        report = executor.run(execution_plan(first), replanner, start_arrangement=believed.arrangement())
        log.close()
        assert report.status == "reached_goal", report.error
        (rc,) = report.recoveries
        assert rc.edge == (1, 2) and "tracking error" in rc.fault and sim.recoveries == 1
        assert [e.edge for e in report.edges] == [(1, 2), (1, 0), (0, 4), (4, 3)]
        assert report.replans[0].cause == "blocked" and report.replans[0].blocked == ((1, 2),)
        vertex, observed, paid, _, blocked, res = replanner.calls[0]
        assert vertex == 1 and blocked == ((1, 2),) and res.path == route_around
        # without the block the believed scene offers the push edge again
        assert planner.replan(vertex, observed, paid).path[:2] == [1, 2]
        assert np.abs(sim.read_joints() - configs[3]).max() < 2e-3
    # the recovery (blocked edge, where the hand stopped and backed off to) and the replan, on the time timeline
    entities = read_rrd_entities(rrd)
    for path in ("/execution/recoveries", "/execution/recoveries/back_off", "/execution/replans"):
        assert "time" in entities[path], path
