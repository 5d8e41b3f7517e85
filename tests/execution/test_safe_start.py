"""Starting and recovering safely: the collision-checked move to the plan's start, the confirmation
before the first motion, and re-sync segments and back-offs checked against the static obstacles.

The backend is a stand-in that records what it is sent (no physics): the checks under test decide
what is sent before any backend is asked. The static obstacle is the test scene's table.
"""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.rerun_log import RerunLog, RerunTarget, read_rrd_entities
from casco_robot.robot import default_robot
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement
from execution.backend import BackendError
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from planning.collision import StaticCollisionChecker
from tests.execution.helpers import SPEED, make_scene, vertex_configs

ONE = Arrangement(np.array([[0.5, 0.0, 0.035]]), np.array([[1.0, 0.0, 0.0, 0.0]]))  # the block
Q = vertex_configs()  # 0 above the start, 1 low at the start, 2 low past the block, 3 above the end
PLAN = Plan([0, 1, 2, 3], Q, [ONE] * 3, [0, 1, 0], [0, 0, 0])
NAMES = ["block"]
# free of the table, but the straight joint segment from here to vertex 0 dips into it (30 % of the way)
Q_DIPPING = np.array([-0.105, 1.085, -0.8, -2.672, -0.301, 2.228, -1.289])
Q_AWAY = Q[0] + np.array([0.3, 0, 0, 0, 0, 0, 0])  # the same pose turned about the base: free to move back


class Arm:
    """A backend stand-in: joints jump to each trajectory's end; ``fault_on`` motions stop at ``stop_at``
    with a BackendError (a reflex); ``end_off`` offsets where given motions end (a contact held the arm)."""

    def __init__(self, q, fault_on=(), stop_at=None, end_off=None):
        self.q = np.array(q, dtype=float)
        self.fault_on, self.stop_at, self.end_off = set(fault_on), stop_at, end_off or {}
        self.sent = []  # (start, end) of every trajectory followed
        self.recoveries = 0

    def read_joints(self):
        return self.q.copy()

    def follow(self, trajectory):
        start = trajectory.sample(np.array([0.0]))[0][0]
        end = trajectory.sample(np.array([trajectory.duration]))[0][0]
        n = len(self.sent)
        self.sent.append((start, end))
        if n in self.fault_on:
            self.q = np.array(self.stop_at, dtype=float)
            raise BackendError("reflex: cartesian_reflex (test)")
        self.q = end + self.end_off.get(n, 0.0)

    def stop(self):
        pass

    def recover(self):
        self.recoveries += 1

    def observe_arrangement(self):
        return None

    def move_to(self, q, speed_factor=0.2):
        self.q = np.array(q, dtype=float)


class Replanner:
    def __init__(self):
        self.calls = []

    def __call__(self, vertex, observed, paid, **extra):
        self.calls.append((vertex, extra))
        return Plan([vertex, 3], Q, [ONE], [0], [0])


@pytest.fixture(scope="module")
def checker():
    return StaticCollisionChecker(make_scene())


def run(arm, checker, confirm=None, **options):
    ex = Executor(
        arm,
        [1.0],
        NAMES,
        ExecutorOptions(robot=RobotSettings(speed_factor=SPEED), **options),
        static_check=checker,
        confirm=confirm,
    )
    return ex.run(PLAN, Replanner(), start_arrangement=ONE)


def test_the_segment_check_names_where_and_what_it_hits(checker):
    assert checker.is_free(Q_DIPPING) and checker.is_free(Q[0])
    hit = checker.segment_collision(Q_DIPPING, Q[0])
    assert hit is not None and "'table'" in hit and "% of the way" in hit
    assert checker.segment_collision(Q_AWAY, Q[0]) is None
    assert checker.segment_collision(Q[0], Q[1]) is None  # a roadmap edge


def test_an_arm_away_from_the_start_is_moved_there_first_then_the_plan_runs(checker):
    arm = Arm(Q_AWAY)
    report = run(arm, checker)
    assert report.status == "reached_goal", report.error
    start, end = arm.sent[0]
    assert np.allclose(start, Q_AWAY) and np.allclose(end, Q[0])  # the move to the start, first
    assert report.start_move == pytest.approx(0.3) and report.start_move_duration > 0
    assert [e.edge for e in report.edges] == [(0, 1), (1, 2), (2, 3)] and len(arm.sent) == 4
    assert report.edges[0].start_time == pytest.approx(report.start_move_duration)


def test_a_move_to_the_start_through_the_table_is_refused_and_nothing_moves(checker):
    arm = Arm(Q_DIPPING)
    with pytest.raises(ExecutionError, match=r"first vertex 0 .*not sent: at \d+ % .*'table'.*by hand") as err:
        run(arm, checker)
    assert arm.sent == [] and err.value.report.status == "fault"
    # without a checker the arm is not moved at all (and the error says why)
    with pytest.raises(ExecutionError, match="no collision checker"):
        run(Arm(Q_AWAY), None)
    with pytest.raises(ExecutionError, match="move_to_start is off"):
        run(Arm(Q_AWAY), checker, move_to_start=False)


def test_the_plan_is_shown_before_the_first_motion_and_a_no_moves_nothing(checker, tmp_path):
    arm = Arm(Q_AWAY)
    shown = []

    def decline(preview):
        shown.append((preview, len(arm.sent)))
        return False

    rrd = tmp_path / "start.rrd"
    log = RerunLog(RerunTarget("save", str(rrd)))
    ex = Executor(
        arm,
        [1.0],
        NAMES,
        ExecutorOptions(robot=RobotSettings(speed_factor=SPEED)),
        rerun=log,
        robot=default_robot(),
        static_check=checker,
        confirm=decline,
    )
    report = ex.run(PLAN, Replanner(), start_arrangement=ONE)
    log.close()
    assert report.status == "declined" and arm.sent == [] and not report.reached_goal
    ((preview, sent_before),) = shown
    assert sent_before == 0
    assert "move 0.300 rad" in preview and "3 edges" in preview
    assert "edge 2 (1->2)" in preview and "pushes block (direct)" in preview
    ent = read_rrd_entities(rrd)
    assert "time" in ent["/execution/start"] and "time" in ent["/execution/start/move"]
    # confirmed: it runs, asked once
    asked = []
    report = run(Arm(Q_AWAY), checker, confirm=lambda p: asked.append(p) or True)
    assert report.status == "reached_goal" and len(asked) == 1


def test_a_back_off_into_the_table_is_not_sent_and_the_run_stops(checker):
    # the reflex on edge 1->2 (motion 1) leaves the arm where the way back to vertex 1 dips into the table
    q_stop = Q[1] + np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert checker.segment_collision(q_stop, Q[1]) is not None
    arm = Arm(Q[0], fault_on={1}, stop_at=q_stop)
    with pytest.raises(ExecutionError, match=r"back-off to vertex 1 is not sent: .*'table'") as err:
        run(arm, checker)
    assert len(arm.sent) == 2 and arm.recoveries == 1  # the edge that faulted; no back-off was sent
    assert err.value.report.status == "fault" and err.value.report.recoveries == []


def test_a_free_back_off_is_still_sent(checker):
    q_stop = 0.7 * Q[1] + 0.3 * Q[2]  # on the edge: the way back is the edge itself
    arm = Arm(Q[0], fault_on={1}, stop_at=q_stop)
    report = run(arm, checker)
    assert report.status == "reached_goal" and len(report.recoveries) == 1
    assert np.allclose(arm.sent[2][0], q_stop) and np.allclose(arm.sent[2][1], Q[1])


def test_a_re_sync_segment_into_the_table_is_not_sent(checker):
    # edge 0->1 ends 0.05 rad off vertex 1 (within the re-sync tolerance), pressed towards the table
    arm = Arm(Q[0], end_off={0: np.array([0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0])})
    with pytest.raises(ExecutionError, match=r"edge 1->2 refused: its re-sync segment .*not sent: .*'table'"):
        run(arm, checker)
    assert len(arm.sent) == 1


def test_a_move_to_the_start_through_a_movable_object_is_refused_and_nothing_moves(checker):
    """The move to the start is in no plan, so it may push nothing: from past the block, low (vertex 2), the
    straight segment back to the start sweeps through the block. Statics alone would send it."""
    from execution.safety import objects_as_obstacles

    assert checker.segment_collision(Q[2], Q[0]) is None  # the table alone: free
    with_objects = StaticCollisionChecker(objects_as_obstacles(make_scene()))
    arm = Arm(Q[2])
    ex = Executor(
        arm,
        [1.0],
        NAMES,
        ExecutorOptions(robot=RobotSettings(speed_factor=SPEED)),
        static_check=checker,
        start_check=with_objects,
    )
    with pytest.raises(ExecutionError, match=r"first vertex 0 .*not sent: at \d+ % .*block \(a movable object\)"):
        ex.run(PLAN, Replanner(), start_arrangement=ONE)
    assert arm.sent == []
    # from a pose clear of every object the move is sent, checked by the same checker
    report = Executor(
        Arm(Q_AWAY),
        [1.0],
        NAMES,
        ExecutorOptions(robot=RobotSettings(speed_factor=SPEED)),
        static_check=checker,
        start_check=with_objects,
    ).run(PLAN, Replanner(), start_arrangement=ONE)
    assert report.status == "reached_goal" and report.start_move == pytest.approx(0.3)
