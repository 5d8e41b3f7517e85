"""FrankaBackend (pylibfranka) against a stand-in that enforces libfranka's control lock.

libfranka refuses ``read_once()`` (and a new control) while an ``ActiveControl`` that did not
finish is alive; a reflex leaves the control unfinished. The executor recovers inside the
``except`` block of the failed ``follow``, whose traceback keeps ``follow``'s frame, and so any
control object it still names, alive: the backend must let go of the control before it stops the
arm, recovers or reads the state.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement
from casco_robot.timing import time_edge
from execution.backend import BackendError, UserStopped
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from execution.franka_backend import FrankaBackend, FrankaOptions
from tests.execution import strict_pylibfranka
from tests.execution.fake_pylibfranka import FakeArm
from tests.execution.helpers import SPEED, vertex_configs

EMPTY = Arrangement(np.zeros((0, 3)), np.zeros((0, 4)))


def strict_franka(q, fail_in: str = "read", **fail) -> tuple[FrankaBackend, FakeArm]:
    arm = FakeArm(q, **fail)
    arm.fail_in = fail_in
    fb = FrankaBackend("robot", FrankaOptions(realtime="ignore"), module=strict_pylibfranka.make_module({"robot": arm}))
    return fb, arm


def test_the_stand_in_holds_the_lock_while_a_control_is_alive_and_unfinished():
    mod = strict_pylibfranka.make_module({"robot": FakeArm(vertex_configs()[0])})
    robot = mod.Robot("robot")
    control = robot.start_joint_position_control(mod.ControllerMode.JointImpedance)
    with pytest.raises(strict_pylibfranka.InvalidOperationException, match="another control"):
        robot.read_once()
    with pytest.raises(RuntimeError, match="another control"):
        robot.start_joint_position_control(mod.ControllerMode.JointImpedance)
    with pytest.raises(RuntimeError, match="another control"):
        robot.automatic_error_recovery()
    del control  # destroying the control gives the lock back
    robot.read_once()
    control = robot.start_joint_position_control(mod.ControllerMode.JointImpedance)
    state, _ = control.readOnce()
    command = mod.JointPositions(state.q)
    command.motion_finished = True
    control.writeOnce(command)  # a finishing write gives it back while the object lives on
    robot.read_once()


@pytest.mark.parametrize("fail_in", ["read", "write"])
def test_after_a_reflex_the_backend_has_let_go_of_the_control(fail_in):
    q = vertex_configs()
    fb, arm = strict_franka(q[1], fail_in, fail_after=200, fail_motions={0})
    with pytest.raises(BackendError, match="reflex") as caught:
        fb.follow(time_edge(q[1], q[2], 0.5))
    assert caught.value.__traceback__ is not None  # the exception (and follow's frame) is still alive here
    assert arm.lock.owner is None and arm.stops == 1
    fb.recover()  # automatic error recovery, then the state: both refused while a control is owned
    assert arm.recoveries == 1 and fb.faulted is None
    assert np.array_equal(fb.read_joints(), arm.written[-1])
    fb.follow(time_edge(fb.read_joints(), q[2], 0.5))  # and the next motion may start
    assert np.allclose(fb.read_joints(), q[2], atol=1e-12) and arm.motions_started == 2


def test_executor_recovers_from_a_reflex_on_the_real_librarys_terms():
    """The executor's recovery (recover, read the joints, back off, replan) runs inside the except block
    of the failed follow; with the control released by the backend it reaches the goal around the edge."""
    q = vertex_configs()
    fb, arm = strict_franka(q[0], fail_after=300, fail_motions={1})

    def replan(vertex, observed, paid, **extra):
        if (vertex, 2) in extra.get("blocked", ()):
            return Plan([vertex, 3, 2], vertex_configs(), [observed] * 2, [0, 0], [0, 0])
        return Plan([vertex, 2], vertex_configs(), [observed], [0], [0])

    plan = Plan([0, 1, 2], vertex_configs(), [EMPTY, EMPTY], [0, 0], [0, 0])
    report = Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
        plan, replan, start_arrangement=EMPTY
    )
    assert report.status == "reached_goal", report.error
    assert arm.recoveries == 1 and arm.motions_started == 5
    (rc,) = report.recoveries
    assert rc.edge == (1, 2) and "reflex" in rc.fault and rc.back_off > 0.01
    assert [e.edge for e in report.edges] == [(0, 1), (1, 2), (1, 3), (3, 2)]
    gc.collect()
    assert arm.lock.owner is None and arm.lock.released == 5


def test_a_user_stop_is_not_recovered_and_ends_the_run_on_the_real_librarys_terms():
    """The operator's user stop aborts the motion like a reflex does, but the executor neither recovers nor
    replans: the run ends "user_stop", and recovery stays refused until the stop is released."""
    q = vertex_configs()
    fb, arm = strict_franka(q[0], fail_after=300, fail_motions={1})
    arm.user_stop = True
    replans = []

    def replan(vertex, observed, paid, **extra):
        replans.append(vertex)
        return Plan([vertex, 3, 2], vertex_configs(), [observed] * 2, [0, 0], [0, 0])

    plan = Plan([0, 1, 2], vertex_configs(), [EMPTY, EMPTY], [0, 0], [0, 0])
    with pytest.raises(ExecutionError, match="user stop was pressed.*never recovered automatically") as err:
        Executor(fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))).run(
            plan, replan, start_arrangement=EMPTY
        )
    assert err.value.report.status == "user_stop" and err.value.report.recoveries == []
    assert replans == [] and arm.recoveries == 0 and arm.motions_started == 2
    with pytest.raises(UserStopped, match="is pressed: release it"):
        fb.recover()
    arm.user_stop_pressed = False  # the operator releases it
    fb.reset()
    assert arm.recoveries == 1 and fb.faulted is None
