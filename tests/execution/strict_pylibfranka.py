"""A stand-in for ``pylibfranka`` that enforces libfranka's control lock, as the real library does.

libfranka's ``Robot`` has one control mutex. ``start_joint_position_control`` takes it and hands it
to the ``ActiveControl`` it returns; the control gives it back only when a ``writeOnce`` carries
``motion_finished`` or when the control object is destroyed. While a control holds it,
``Robot.read_once()`` and another ``start_*_control`` raise ``InvalidOperationException`` (a
RuntimeError in the bindings): "Cannot perform this operation while another control or read
operation is running". A reflex surfaces as ``ControlException`` from the control's
``readOnce`` (or ``writeOnce``) and leaves the control unfinished, so the lock stays held until the
object is gone.

This stand-in also refuses ``automatic_error_recovery`` while a control is owned. (libfranka's own
``Robot::automaticErrorRecovery`` takes no lock in the sources read; the robot is still in the
aborted motion then, and a recovery is only meaningful once the client has let go of it.)

In CPython an object is destroyed when its last reference goes, as a pybind11-held C++ object
is. A Python ``readOnce`` that raises would keep its control alive through the traceback's frame
(``self``); the C++ method has no such frame, so the stand-in drops ``self`` before raising.

``make_module(arms)`` returns the module; ``arms`` maps addresses to
:class:`tests.execution.fake_pylibfranka.FakeArm` (``fail_after``, ``fail_motions``,
``refuse_recovery`` as there; ``user_stop``: the failure is the user stop, which leaves the state's
``robot_mode`` at ``kUserStopped`` and refuses recovery while ``user_stop_pressed``; the reflex is raised from ``readOnce`` of the next cycle, or from
``writeOnce`` when the arm's ``fail_in`` is "write").
"""

from __future__ import annotations

import types
import weakref

import numpy as np

from tests.execution.fake_pylibfranka import ControlException, FakeArm, FrankaException, NetworkException

REFLEX = "libfranka: Move command aborted: motion aborted by reflex! ['cartesian_reflex']"
USER_STOP = "libfranka: Move command aborted: User Stop pressed!"


class InvalidOperationException(RuntimeError):
    pass


def make_module(arms: dict[str, FakeArm]) -> types.ModuleType:
    mod = types.ModuleType("pylibfranka")
    mod.FrankaException, mod.NetworkException, mod.ControlException = (
        FrankaException,
        NetworkException,
        ControlException,
    )
    mod.InvalidOperationException = InvalidOperationException

    class RealtimeConfig:
        kEnforce, kIgnore = "kEnforce", "kIgnore"

    class ControllerMode:
        JointImpedance, CartesianImpedance = "JointImpedance", "CartesianImpedance"

    class Duration:
        def __init__(self, s):
            self._s = s

        def to_sec(self):
            return self._s

    class JointPositions:
        def __init__(self, q):
            if len(q) != 7:
                raise TypeError("JointPositions needs 7 values")
            self.q = [float(v) for v in q]
            self.motion_finished = False

    class RobotMode:
        kOther, kIdle, kMove, kGuiding, kReflex, kUserStopped, kAutomaticErrorRecovery = range(7)

    mod.RobotMode = RobotMode

    class RobotState:
        def __init__(self, q, user_stopped=False):
            self.q = list(q)
            self.robot_mode = RobotMode.kUserStopped if user_stopped else RobotMode.kIdle

    class Lock:
        """The control mutex of one Robot: the ActiveControl holding it, or None."""

        def __init__(self):
            self._owner = None  # a weak reference: the mutex does not keep its control alive
            self.released = 0  # how often a control gave it back (finished or destroyed)

        @property
        def owner(self):
            return None if self._owner is None else self._owner()

        def take(self, control):
            self._owner = weakref.ref(control, self._destroyed)

        def _destroyed(self, ref):
            if self._owner is ref:  # the control died holding the lock: that gives it back
                self._owner = None
                self.released += 1

        def give_back(self, control):
            if self.owner is control:
                self._owner = None
                self.released += 1

        def check(self, what):
            if self.owner is not None:
                raise InvalidOperationException(
                    f"libfranka robot: Cannot perform this operation while another control or read operation is running. ({what})"
                )

    class ActiveControl:
        def __init__(self, robot, lock):
            self.arm, self.lock = robot.arm, lock
            self.first, self.cycles, self.finished, self.reflex = True, 0, False, False
            self.motion = self.arm.motions_started - 1
            lock.take(self)

        def _failing(self):
            arm = self.arm
            return (
                arm.fail_after is not None
                and (arm.fail_motions is None or self.motion in arm.fail_motions)
                and self.cycles >= arm.fail_after
            )

        def readOnce(self):
            if self.finished:
                raise ControlException("readOnce must not be called after the motion has finished.")
            if self.reflex or (self._failing() and getattr(self.arm, "fail_in", "read") == "read"):
                self.reflex = True
                error = self.arm.fail_with or ControlException(USER_STOP if self.arm.user_stop else REFLEX)
                self.arm.user_stop_pressed = self.arm.user_stop
                del self  # the C++ readOnce leaves no frame that keeps the control alive
                raise error
            d = Duration(0.0 if self.first else 0.001)
            self.first = False
            return RobotState(self.arm.q), d

        def writeOnce(self, command):
            if self.finished:
                raise ControlException("writeOnce must not be called after the motion has finished.")
            if self._failing() and getattr(self.arm, "fail_in", "read") == "write":
                self.reflex = True
                error = self.arm.fail_with or ControlException(REFLEX)
                del self, command
                raise error
            self.cycles += 1
            self.arm.written.append(np.array(command.q))
            self.arm.finished_flags.append(bool(command.motion_finished))
            self.arm.q = np.array(command.q)
            if command.motion_finished:
                self.finished = True
                self.lock.give_back(self)

    class Robot:
        def __init__(self, address, realtime_config=RealtimeConfig.kEnforce):
            if address not in arms:
                raise NetworkException(
                    "libfranka: Connection to FCI refused. Please install FCI feature or enable FCI mode in Desk."
                )
            self.arm = arms[address]
            self.lock = Lock()
            self.arm.lock = self.lock

        def read_once(self):
            self.lock.check("read_once")
            return RobotState(self.arm.q, self.arm.user_stop_pressed)

        def start_joint_position_control(self, mode):
            self.lock.check("start_joint_position_control")
            self.arm.motions_started += 1
            return ActiveControl(self, self.lock)

        def stop(self):
            self.arm.stops += 1

        def automatic_error_recovery(self):
            self.lock.check("automatic_error_recovery")
            if self.arm.user_stop_pressed:
                raise ControlException("libfranka: Automatic Error Recovery command aborted: User Stop pressed!")
            if self.arm.refuse_recovery:
                raise ControlException("libfranka: automatic error recovery failed: the robot is in a safety state")
            self.arm.recoveries += 1

        def set_collision_behavior(self, *thresholds):
            self.arm.collision_thresholds = thresholds

    mod.RealtimeConfig, mod.ControllerMode, mod.Duration = RealtimeConfig, ControllerMode, Duration
    mod.JointPositions, mod.RobotState, mod.Robot = JointPositions, RobotState, Robot
    return mod
