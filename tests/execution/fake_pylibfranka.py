"""A stand-in for the ``pylibfranka`` module with the same names and the same ways of failing.

``make_module(arms)`` returns a module object; ``arms`` maps robot addresses to FakeArm. An
address not in it raises NetworkException in Robot(), as libfranka does when nothing answers.
"""

from __future__ import annotations

import types

import numpy as np


class FrankaException(Exception):
    pass


class NetworkException(RuntimeError):
    pass


class ControlException(RuntimeError):
    pass


class FakeArm:
    """Joint state plus everything written to it. ``fail_after`` cycles of a motion, the next write raises
    ControlException: in every motion, or only in the motions (0-based, in order started) ``fail_motions``
    names; ``refuse_recovery``: automatic_error_recovery raises ControlException."""

    def __init__(
        self,
        q,
        fail_after: int | None = None,
        fail_with: BaseException | None = None,
        fail_motions: set[int] | None = None,
        refuse_recovery: bool = False,
    ):
        self.q = np.array(q, dtype=float)
        self.fail_after = fail_after
        self.fail_motions = fail_motions
        self.refuse_recovery = refuse_recovery
        self.fail_with = fail_with  # raised instead of the reflex ControlException
        self.written: list[np.ndarray] = []  # every command of every motion
        self.finished_flags: list[bool] = []
        self.motions_started = 0
        self.stops = 0
        self.recoveries = 0
        self.collision_thresholds = None  # what set_collision_behavior was given
        self.user_stop = False  # the failure is the operator's user stop (strict stand-in only)
        self.user_stop_pressed = False


def make_module(arms: dict[str, FakeArm]) -> types.ModuleType:
    mod = types.ModuleType("pylibfranka")
    mod.FrankaException, mod.NetworkException, mod.ControlException = (
        FrankaException,
        NetworkException,
        ControlException,
    )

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

    class RobotState:
        def __init__(self, q):
            self.q = list(q)

    class ActiveControl:
        def __init__(self, arm):
            self.arm, self.first, self.cycles = arm, True, 0
            self.motion = arm.motions_started - 1

        def readOnce(self):
            d = Duration(0.0 if self.first else 0.001)
            self.first = False
            return RobotState(self.arm.q), d

        def writeOnce(self, command):
            arm = self.arm
            failing = arm.fail_motions is None or self.motion in arm.fail_motions
            if arm.fail_after is not None and failing and self.cycles >= arm.fail_after:
                if arm.fail_with is not None:
                    raise arm.fail_with
                raise ControlException(
                    "libfranka: Move command aborted: motion aborted by reflex! ['joint_motion_generator_velocity_discontinuity']"
                )
            self.cycles += 1
            arm.written.append(np.array(command.q))
            arm.finished_flags.append(bool(command.motion_finished))
            arm.q = np.array(command.q)

    class Robot:
        def __init__(self, address, realtime_config=RealtimeConfig.kEnforce):
            if address not in arms:
                raise NetworkException(
                    "libfranka: Connection to FCI refused. Please install FCI feature or enable FCI mode in Desk."
                )
            self.arm = arms[address]

        def read_once(self):
            return RobotState(self.arm.q)

        def start_joint_position_control(self, mode):
            self.arm.motions_started += 1
            return ActiveControl(self.arm)

        def stop(self):
            self.arm.stops += 1

        def automatic_error_recovery(self):
            if self.arm.refuse_recovery:
                raise ControlException("libfranka: automatic error recovery failed: the robot is in a safety state")
            self.arm.recoveries += 1

        def set_collision_behavior(self, *thresholds):
            self.arm.collision_thresholds = thresholds

    mod.RealtimeConfig, mod.ControllerMode, mod.Duration = RealtimeConfig, ControllerMode, Duration
    mod.JointPositions, mod.RobotState, mod.Robot = JointPositions, RobotState, Robot
    return mod
