"""Real Franka backend on the official ``pylibfranka`` bindings (optional extra ``casco-robot[franka]``).

A trajectory is checked in full before the control loop starts (:func:`validate_trajectory`
at 1 kHz, then the exact command stream once more), and every command is checked again right
before it is written. The stream starts where the arm really is: the small offset between the
measured joints and the edge's first vertex is blended out along the path parameter,
``q_cmd(t) = q(t) + (1 - s(t)) (q_measured - q_u)``, so the first command equals the current
position (libfranka rejects a jump) and the edge still ends exactly at q_v. Any exception in the
control loop stops the arm, puts the backend in fault state and is re-raised as BackendError.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from casco_robot.errors import ConfigError, TrajectoryError
from casco_robot.robot_settings import RobotSettings, shared_robot
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory, Limits, check_limits
from execution.backend import BackendError, TrajectoryCheck, UserStopped, move_to, validate_trajectory
from execution.reflexes import collision_thresholds

NOT_INSTALLED = "pylibfranka is not installed: pip install casco-robot[franka]"


class FrankaUnavailable(BackendError):
    """pylibfranka is missing, or no robot answers at the given address."""


def import_pylibfranka() -> ModuleType:
    """The ``pylibfranka`` module, or FrankaUnavailable saying how to install it."""
    try:
        return importlib.import_module("pylibfranka")
    except ImportError as e:
        raise FrankaUnavailable(f"{NOT_INSTALLED} ({e})") from e


@dataclass
class FrankaOptions:
    """Settings of the Franka backend.

    ``backend``: which library drives the arm for ``--robot franka``: "franky" (franky-control: its
    1 kHz loop in C++, the ``[franky]`` table's options; docs/robot.md#recommendation-for---robot-franka)
    or "pylibfranka" (this module: the loop in Python, for robots franky does not serve); the
    remaining fields are this module's.

    ``realtime``: "enforce" (libfranka refuses to run without a real-time kernel) or "ignore".
    ``controller``: the robot's internal controller tracking the joint positions,
    "joint_impedance" or "cartesian_impedance".
    ``check``: the pre-motion check (None = the robot section's arm at full limits, 1 kHz).
    ``collision_thresholds``: (lower torque 7, upper torque 7, lower force 6, upper force 6)
    passed to ``set_collision_behavior`` at connection, or None to keep the robot's settings.
    ``robot``: the robot section (read, not copied); its ``force_limit`` (N), the planner's, sets
    the thresholds ``collision_thresholds_for(force_limit)`` when ``collision_thresholds`` is None,
    so a plan never needs a push the reflexes stop.
    ``final_tolerance``: largest joint error (rad) at the end of a trajectory before the motion
    counts as failed (the arm was held back, for example by an unexpectedly heavy object).
    """

    backend: str = "franky"
    realtime: str = "enforce"
    controller: str = "joint_impedance"
    check: TrajectoryCheck | None = None
    collision_thresholds: tuple | None = None
    robot: RobotSettings = shared_robot()
    final_tolerance: float = 0.02

    def validate(self) -> None:
        """ConfigError naming the first field out of its choices or range."""
        for name, choices in (
            ("backend", BACKENDS),
            ("realtime", ("enforce", "ignore")),
            ("controller", ("joint_impedance", "cartesian_impedance")),
        ):
            if getattr(self, name) not in choices:
                raise ConfigError(f"FrankaOptions.{name} must be one of {choices}, got {getattr(self, name)!r}")
        if not (isinstance(self.final_tolerance, (int, float)) and 0 < self.final_tolerance < np.inf):
            raise ConfigError(
                f"FrankaOptions.final_tolerance must be a finite number > 0, got {self.final_tolerance!r}"
            )


BACKENDS = ("franky", "pylibfranka")


def collision_thresholds_for(force_limit: float) -> tuple:
    """``set_collision_behavior`` thresholds whose reflex stops the arm at a contact force of ``force_limit``
    N (:func:`execution.reflexes.collision_thresholds`): Cartesian force thresholds = the limit, moments
    the limit on a 0.1 m lever, joint torque thresholds the limit on each joint's longest lever, capped
    below the torque limits (at the torque limits the joint-side detection would be off). pylibfranka
    has no reactions, so the reflex itself is the stop at the planner's force limit."""
    if isinstance(force_limit, bool) or not isinstance(force_limit, (int, float)) or not float(force_limit) > 0:
        raise BackendError(f"force_limit must be > 0 N, got {force_limit!r}")
    return collision_thresholds(float(force_limit)).as_lists()


class FrankaBackend:
    """A Franka Panda reached through libfranka's FCI at ``address``.

    ``observer()`` returns the observed arrangement (camera + perception); without one the
    backend cannot see objects and ``observe_arrangement`` returns None. ``module`` replaces the
    imported pylibfranka (tests inject a fake). Counters: ``follow_calls``, ``executed``,
    ``commands_sent`` (control-loop writes in total), ``faulted`` (message or None).
    """

    def __init__(
        self,
        address: str,
        options: FrankaOptions | None = None,
        observer: Callable[[], Arrangement | None] | None = None,
        module: ModuleType | Any = None,  # pylibfranka, or a stand-in with its API (tests)
    ) -> None:
        self.franka = module if module is not None else import_pylibfranka()
        self.address = address
        self.options = options or FrankaOptions()
        self.observer = observer
        o, fr = self.options, self.franka
        if o.realtime not in ("enforce", "ignore"):
            raise BackendError(f"FrankaOptions.realtime must be 'enforce' or 'ignore', got {o.realtime!r}")
        if o.controller not in ("joint_impedance", "cartesian_impedance"):
            raise BackendError(
                f"FrankaOptions.controller must be 'joint_impedance' or 'cartesian_impedance', got {o.controller!r}"
            )
        rt = fr.RealtimeConfig.kEnforce if o.realtime == "enforce" else fr.RealtimeConfig.kIgnore
        self._mode = (
            fr.ControllerMode.JointImpedance
            if o.controller == "joint_impedance"
            else fr.ControllerMode.CartesianImpedance
        )
        try:
            self.robot = fr.Robot(address, rt)
        except (
            Exception
        ) as e:  # NetworkException, IncompatibleVersion, RealtimeException: all mean "no usable robot here"
            raise FrankaUnavailable(f"no Franka robot reachable at address {address!r}: {type(e).__name__}: {e}") from e
        thresholds = o.collision_thresholds
        if thresholds is None and o.robot.force_limit is not None:
            thresholds = collision_thresholds_for(o.robot.force_limit)
        if thresholds is not None:
            self.robot.set_collision_behavior(*[list(map(float, x)) for x in thresholds])
        self._full = Limits.of(o.robot.arm, 1.0)  # the hardware's limits, not the planner's speed
        self.faulted: str | None = None
        self.follow_calls = 0
        self.executed = 0
        self.commands_sent = 0

    # ------------------------------------------------------------------ state

    def read_joints(self) -> np.ndarray:
        return np.array(self.robot.read_once().q, dtype=float)

    def observe_arrangement(self) -> Arrangement | None:
        return self.observer() if self.observer is not None else None

    def move_to(self, q: np.ndarray, speed_factor: float = 0.2) -> None:
        move_to(self, q, speed_factor, self.options.robot.arm)

    def stop(self) -> None:
        try:
            self.robot.stop()
        except Exception as e:
            raise BackendError(f"Franka at {self.address!r} did not accept stop(): {type(e).__name__}: {e}") from e

    def user_stopped(self) -> bool:
        """The robot's state reports the user stop pressed (``RobotMode.kUserStopped``)."""
        try:
            mode = self.robot.read_once().robot_mode
            return bool(mode == self.franka.RobotMode.kUserStopped)
        except Exception:  # no state: the fault at hand is what gets reported
            return False

    def recover(self) -> None:
        """The executor's recovery after a reflex: libfranka's automatic error recovery (as :meth:`reset`);
        the arm stays where the reflex stopped it. BackendError when the robot refuses; UserStopped while the
        user stop is pressed. ``follow`` has released its control (libfranka refuses recovery and reads while
        one is owned)."""
        if self.user_stopped():
            raise UserStopped(f"the user stop of the Franka at {self.address!r} is pressed: release it, then reset()")
        self.reset()

    def reset(self) -> None:
        """Run libfranka's automatic error recovery and clear the fault state (the operator's decision)."""
        try:
            self.robot.automatic_error_recovery()
        except Exception as e:
            raise BackendError(
                f"error recovery failed on the Franka at {self.address!r}: {type(e).__name__}: {e}"
            ) from e
        self.faulted = None

    # ------------------------------------------------------------------ motion

    def command_stream(self, trajectory: EdgeTrajectory, q_measured: np.ndarray) -> np.ndarray:
        """The 1 kHz joint-position commands for ``trajectory`` from ``q_measured``, checked against the limits."""
        check = self.options.check or TrajectoryCheck()
        t, q, _, _, _ = validate_trajectory(trajectory, q_measured, check)
        offset = np.asarray(q_measured, dtype=float) - q[0]
        s, sd, sdd, sddd = trajectory.path_parameter(t)
        d = trajectory.delta
        cmd = q + np.outer(1.0 - s, offset)
        # Exact derivatives of the blended stream: the offset term only subtracts (s', s'', s''') * offset.
        qd, qdd, qddd = (np.outer(x, d) - np.outer(x, offset) for x in (sd, sdd, sddd))
        bad = check_limits(cmd, qd, qdd, qddd, check.limits or self._full, tol=check.limit_tolerance)
        if bad:
            raise TrajectoryError(
                f"command stream to the Franka at {self.address!r} would violate the limits: {'; '.join(bad)}"
            )
        return cmd

    def follow(self, trajectory: EdgeTrajectory) -> None:
        """Stream ``trajectory`` in libfranka's 1 kHz loop. TrajectoryError: nothing moved. BackendError: the arm stopped on a fault."""
        self.follow_calls += 1
        if self.faulted is not None:
            raise BackendError(
                f"Franka at {self.address!r} is in fault state ({self.faulted}); call reset() after checking the robot"
            )
        q_measured = self.read_joints()
        cmd = self.command_stream(trajectory, q_measured)
        rate = (self.options.check or TrajectoryCheck()).rate_hz
        full = self._full
        v_step = full.velocity / rate * (1.0 + 1e-6)
        fr = self.franka
        self.executed += 1
        last = len(cmd) - 1
        elapsed, k_prev = 0.0, 0
        # libfranka's control lock: the ActiveControl holds the robot's control mutex until a write with
        # motion_finished or until the object is destroyed; meanwhile read_once(), another control (and
        # recovery) are refused. After a fault the caller recovers inside its except block, whose
        # traceback keeps this frame alive, so the control is dropped here before stop() and the raise.
        control = None
        try:
            control = self.robot.start_joint_position_control(self._mode)
            while True:
                _, period = control.readOnce()
                elapsed += period.to_sec()
                k = min(int(round(elapsed * rate)), last)
                q_k = cmd[k]
                # Last line of defence: a command the pre-check did not see (index arithmetic gone wrong) is never written.
                if (
                    np.any(q_k < full.q_min)
                    or np.any(q_k > full.q_max)
                    or np.any(np.abs(q_k - cmd[k_prev]) > v_step * max(k - k_prev, 1))
                ):
                    raise TrajectoryError(f"command {k} failed the per-cycle limit check")
                command = fr.JointPositions(q_k.tolist())
                if k == last:
                    command.motion_finished = True
                control.writeOnce(command)
                self.commands_sent += 1
                k_prev = k
                if k == last:
                    break
        except BaseException as e:  # also Ctrl-C: the arm must never be left with a half-streamed motion
            control = None  # release the control lock (destroying the ActiveControl) before anything else
            self.faulted = f"{type(e).__name__}: {e}"
            try:
                self.robot.stop()
            except Exception as stop_error:  # report both; the original fault is what matters
                self.faulted += f" (stop() also failed: {stop_error})"
            if not isinstance(e, Exception):
                raise
            if self.user_stopped():
                raise UserStopped(
                    f"the user stop was pressed on the Franka at {self.address!r} {elapsed:.3f} s into a "
                    f"{trajectory.duration:.3f} s trajectory ({self.faulted}); the arm holds where it is"
                ) from e
            raise BackendError(
                f"Franka at {self.address!r} stopped {elapsed:.3f} s into a {trajectory.duration:.3f} s trajectory: {self.faulted}"
            ) from e
        control = None  # finished: the last write released the lock; the object goes too
        q_end = self.read_joints()
        err = np.abs(q_end - trajectory.q_end)
        if err.max() > self.options.final_tolerance:
            self.faulted = f"arm ended {err.max():.3f} rad from the trajectory's end (joint {int(err.argmax()) + 1})"
            raise BackendError(f"Franka at {self.address!r}: {self.faulted}")
