"""Franka backend on franky (``franky-control``: a C++ 1 kHz control loop with Ruckig, optional extra
``casco-robot[franka]``).

The edge is executed by franky's own Ruckig, configured so that it produces exactly the
project's time law (:mod:`casco_robot.timing`): the straight segment from where the robot's
commanded position is (``RobotState.q_d``, franky's start) to q_v, with the path parameter timed
rest to rest under the edge's limits. Before each motion the robot's joint limits are set to the
edge's path-parameter limits times each joint's share of the motion, ``v_i = v_s |dq_i|`` (likewise
acceleration and jerk), so every joint's time-optimal profile is the same profile of s: franky's
time-synchronised Ruckig then moves all joints along the segment with s(t) equal to ours (joints
that barely move keep a floor of ``LIMIT_FLOOR`` times their full limits). Offline, with the Ruckig
library in franky's configuration (:func:`ruckig_commands`), this reproduces the timed edge to
2e-13 rad on 50 random edges; franky's global limits with a speed factor leave the segment by up
to 3 cm-rad. On franky-sim franky's commands equal that replica bit for bit from the start state
the simulator reports (docs/robot.md). franky's command k is the time law at (k + 1) ms.

- Contact: a franky reaction (``Measure.FORCE_X/Y/Z``, the estimated external force at the hand)
  replaces the motion with a ``JointStopMotion`` when the force exceeds the force limit (the
  planner's ``force_limit``, :data:`execution.reflexes.DEFAULT_FORCE_LIMIT` when unset): a
  controlled stop along the edge, told by the commanded position ending short of q_v and reported
  as BackendError so the executor backs off and replans with the edge blocked. The firmware's
  collision reflex (``set_collision_behavior``) is the backstop at ``reflex_margin`` times the
  limit (:func:`execution.reflexes.collision_thresholds`).
- A reflex or any control error (``franky.ControlException``) puts the backend in fault state;
  ``recover()`` runs franky's ``recover_from_errors`` (libfranka's automatic error recovery).
- The connected robot's model is read from the URDF the robot serves (``Robot.model_urdf``); a
  robot that is not the configured model (fr3 | panda) is refused at connection. franky-control
  from PyPI speaks the FR3's robot server version (10); a Panda answers with an incompatible
  version, which is refused with that reason.
- Every trajectory passes :func:`execution.backend.validate_trajectory` at 1 kHz against the
  configured arm's limits (``[robot] model``: the FR3's joint ranges, velocity, acceleration, jerk
  and position-based velocity limits, casco_robot.robot_settings.FR3), and the command stream
  franky will send is checked the same way, before anything moves.
- ``record_cycles``: a Python callback in franky's control loop records every cycle (command,
  measured joints, time step) for :class:`CycleStats`, another the stop's time. Off by default: on
  a real robot a callback that waits for Python's GIL delays the 1 kHz loop; without one no Python
  runs in it.
"""

from __future__ import annotations

import importlib
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from casco_robot.errors import ConfigError, TrajectoryError
from casco_robot.robot_settings import RobotSettings, shared_robot
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory, Limits, check_limits
from execution.backend import BackendError, TrajectoryCheck, UserStopped, move_to, validate_trajectory
from execution.reflexes import DEFAULT_FORCE_LIMIT, CollisionThresholds, collision_thresholds

NOT_INSTALLED = "franky is not installed: pip install 'casco-robot[franka]' (the franky-control package)"
MODELS = ("fr3", "panda")
LIMIT_FLOOR = 1e-3  # share of a joint's full limits kept by a joint the edge barely moves (see edge_limits)
MAX_CUTOFF_HZ = 1000.0  # libfranka's kMaxCutoffFrequency: its low-pass filter on the command is off


def edge_limits(
    trajectory: EdgeTrajectory, q_start: np.ndarray, maxima: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint velocity, acceleration and jerk limits under which Ruckig moves from ``q_start`` to the edge's
    end with the edge's own profile of s: the edge's path-parameter limits (v_s = min_i v_i / |dq_i|, as
    :class:`casco_robot.timing.EdgeTrajectory` computes them) times each joint's distance to go, so every
    joint's time-optimal profile is the same s(t). A joint that barely moves keeps ``LIMIT_FLOOR`` of
    its full Panda limits (a zero limit is no valid Ruckig input, and franky-sim's start state is not
    exactly at rest); it then deviates from the segment by at most its own short travel (1.2e-4 rad
    at most on 50 random edges). ``maxima``: the robot's own maxima (franky's ``*_limit.max``), which no
    limit exceeds."""
    span = np.abs(trajectory.delta)
    moving = span > 1e-12
    lim = trajectory.limits
    full = Limits.of(lim.arm, 1.0)
    d = np.abs(trajectory.q_end - np.asarray(q_start, dtype=float))
    out = []
    for k, (x, f) in enumerate(
        zip((lim.velocity, lim.acceleration, lim.jerk), (full.velocity, full.acceleration, full.jerk))
    ):
        ratio = float(np.min(x[moving] / span[moving])) * (1 - 1e-9) if moving.any() else 0.0
        y = np.maximum(ratio * d, LIMIT_FLOOR * f)
        out.append(np.minimum(y, maxima[k]) if maxima is not None else y)
    return out[0], out[1], out[2]


def ruckig_commands(
    q_start: np.ndarray,
    q_end: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray, np.ndarray],
    rate_hz: float = 1000.0,
    velocity: np.ndarray | None = None,
    acceleration: np.ndarray | None = None,
) -> np.ndarray:
    """The joint commands franky's ``JointWaypointMotion`` computes from ``q_start`` (at rest, or with the
    commanded ``velocity`` / ``acceleration`` it starts from) to ``q_end`` under ``limits`` (Ruckig, time
    synchronisation, one update per cycle; command k is the state after k + 1 cycles), with the
    ``ruckig`` package: an offline replica of franky's planner that needs no robot."""
    import ruckig

    otg = ruckig.Ruckig(7, 1.0 / rate_hz)
    inp, out = ruckig.InputParameter(7), ruckig.OutputParameter(7)
    v0 = np.zeros(7) if velocity is None else np.asarray(velocity, dtype=float)
    a0 = np.zeros(7) if acceleration is None else np.asarray(acceleration, dtype=float)
    inp.current_position = list(map(float, q_start))
    inp.current_velocity, inp.current_acceleration = list(map(float, v0)), list(map(float, a0))
    inp.target_position, inp.target_velocity, inp.target_acceleration = list(map(float, q_end)), [0.0] * 7, [0.0] * 7
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (list(map(float, x)) for x in limits)
    inp.synchronization = ruckig.Synchronization.Time
    commands = []
    while True:
        result = otg.update(inp, out)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise TrajectoryError(f"Ruckig refused the edge: {result}")
        out.pass_to_input(inp)
        commands.append(list(inp.current_position))
        if result == ruckig.Result.Finished:
            return np.array(commands)


class FrankyUnavailable(BackendError):
    """franky is missing, no robot answers at the address, or the robot is not the configured model."""


def import_franky() -> ModuleType:
    """The ``franky`` module, or FrankyUnavailable saying how to install it."""
    try:
        return importlib.import_module("franky")
    except ImportError as e:
        raise FrankyUnavailable(f"{NOT_INSTALLED} ({e})") from e


def robot_model_of(urdf: str) -> str | None:
    """ "fr3" or "panda" from the URDF a robot serves (its robot name, else its joint names); None if neither."""
    m = re.search(r"<robot\b[^>]*\bname\s*=\s*[\"']([^\"']+)", urdf)
    name = m.group(1).lower() if m else ""
    for model in MODELS:
        if model in name:
            return model
    found = [model for model in MODELS if f'name="{model}_joint1"' in urdf]
    return found[0] if len(found) == 1 else None


@dataclass
class FrankyOptions:
    """Settings of the franky backend.

    ``robot``: the robot section (read, not copied): its ``model`` ("fr3" or "panda"; a robot that
    tells another model is refused) and its ``force_limit``. ``realtime``: "enforce" (no real-time kernel: no connection) or "ignore".
    ``controller``: the robot's internal controller, "joint_impedance" or "cartesian_impedance".
    ``check``: the pre-motion check (None: Panda limits at 1 kHz).
    The robot section's ``force_limit``: contact force (N) at which the motion stops, the planner's;
    None: :data:`execution.reflexes.DEFAULT_FORCE_LIMIT`.
    ``reflex_margin``: the firmware's collision reflex fires at this multiple of the force limit.
    ``final_tolerance``: largest joint error (rad) once the arm has settled at the end of an edge.
    ``settle_tolerance`` / ``settle_timeout``: after a motion the backend waits (at most
    ``settle_timeout`` s) for the measured joints to come within ``settle_tolerance`` (rad) of the
    commanded ones, so ``read_joints`` tells where the arm is, not where it passes.
    ``motion_timeout``: a motion still running this long (s) past three times the law's duration is
    stopped and reported as a fault.
    ``rest_timeout``: how long (s) to wait before a motion for the commanded state (franky's start) to
    be at rest, below ``rest_velocity`` (rad/s) and ``rest_acceleration`` (rad/s²); a real robot's
    commanded state is exactly at rest after a motion, franky-sim's derivatives are filtered finite
    differences that decay over ~1 s (a start acceleration of 0.05 rad/s² moved the executed path
    7.5e-4 rad off the time law, 1e-3 rad/s² 6e-5 rad). After the timeout the motion starts anyway.
    ``record_cycles``: record every control cycle (see the module docstring) into ``last_cycles``.
    ``stop_after_s``: a test hook: the stop reaction also fires this long into every motion, as a
    contact would (franky-sim estimates no external force).
    """

    robot: RobotSettings = shared_robot()
    realtime: str = "enforce"
    controller: str = "joint_impedance"
    check: TrajectoryCheck | None = None
    reflex_margin: float = 1.5
    final_tolerance: float = 0.02
    settle_tolerance: float = 1e-3
    motion_timeout: float = 10.0
    settle_timeout: float = 2.0
    rest_timeout: float = 1.0
    rest_velocity: float = 1e-3
    rest_acceleration: float = 1e-3
    record_cycles: bool = False
    stop_after_s: float | None = None

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field."""
        if self.realtime not in ("enforce", "ignore"):
            raise ConfigError(f"FrankyOptions.realtime must be 'enforce' or 'ignore', got {self.realtime!r}")
        if self.controller not in ("joint_impedance", "cartesian_impedance"):
            raise ConfigError(
                f"FrankyOptions.controller must be 'joint_impedance' or 'cartesian_impedance', got {self.controller!r}"
            )
        for name in (
            "reflex_margin",
            "final_tolerance",
            "settle_tolerance",
            "settle_timeout",
            "motion_timeout",
            "rest_timeout",
            "rest_velocity",
            "rest_acceleration",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < np.inf:
                raise ConfigError(f"FrankyOptions.{name} must be a finite number > 0, got {v!r}")
        if self.reflex_margin < 1.0:
            raise ConfigError(
                f"FrankyOptions.reflex_margin must be >= 1 (the reflex backs the stop), got {self.reflex_margin}"
            )

    @property
    def effective_force_limit(self) -> float:
        f = self.robot.force_limit
        return float(f) if f is not None else DEFAULT_FORCE_LIMIT


@dataclass
class CycleStats:
    """One motion's control cycles as franky's loop saw them (``record_cycles``).

    ``cycles``: control-loop calls; ``missed``: robot cycles (1 ms) between two calls beyond the first
    (libfranka's ``time_step`` > 1 ms: state packets the loop did not get in time);
    ``max_step``: largest joint command change between two calls (rad); ``max_tracking``: largest
    |measured - commanded| joint error (rad), the measured joints against the command sent before; ``max_deviation``: largest |command - time law| (rad),
    the time law sampled at the robot time plus one cycle (franky's command k is the law at k + 1 ms);
    ``max_off_path``: largest distance (rad, per joint) of a command from the straight segment it should
    stay on, whatever its timing (the roadmap checked that segment);
    ``duration``: the law's duration and ``robot_time`` the motion's length in robot time (s);
    ``wall``: wall time of the move (s); ``start_velocity`` / ``start_acceleration``: the largest
    commanded joint velocity (rad/s) and acceleration (rad/s²) franky started its Ruckig from (zero on a
    robot at rest; franky-sim reports filtered finite differences).
    """

    cycles: int = 0
    missed: int = 0
    max_step: float = 0.0
    max_tracking: float = 0.0
    max_deviation: float = 0.0
    max_off_path: float = 0.0
    duration: float = 0.0
    robot_time: float = 0.0
    wall: float = 0.0
    start_velocity: float = 0.0
    start_acceleration: float = 0.0
    time_steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    commands: np.ndarray = field(default_factory=lambda: np.zeros((0, 7)))
    start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # (q_d, dq_d, ddq_d) franky started from
    law: EdgeTrajectory | None = None  # the timed edge
    limits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the joint limits franky was given


class FrankyBackend:
    """A Franka reached through franky at ``address`` (see the module docstring).

    ``observer()`` returns the observed arrangement (camera + perception), or the backend is blind.
    ``module`` replaces the imported franky (tests). Counters: ``follow_calls``, ``executed``,
    ``stops`` (motions the force reaction stopped), ``recoveries``; ``faulted`` (message or None);
    ``last_cycles`` (CycleStats of the last motion when ``record_cycles``); ``connect_time`` (s).
    """

    def __init__(
        self,
        address: str,
        options: FrankyOptions | None = None,
        observer: Callable[[], Arrangement | None] | None = None,
        module: ModuleType | None = None,
    ):
        self.options = options or FrankyOptions()
        self.options.validate()
        self.franky: Any = module if module is not None else import_franky()
        self.address = address
        self.observer = observer
        o, fr = self.options, self.franky
        rt = fr.RealtimeConfig.Enforce if o.realtime == "enforce" else fr.RealtimeConfig.Ignore
        mode = (
            fr.ControllerMode.JointImpedance
            if o.controller == "joint_impedance"
            else fr.ControllerMode.CartesianImpedance
        )
        t0 = time.perf_counter()
        try:
            self.robot: Any = fr.Robot(address, relative_dynamics_factor=1.0, controller_mode=mode, realtime_config=rt)
        except Exception as e:  # NetworkException, IncompatibleVersionException, RealtimeException: no usable robot
            why = f"{type(e).__name__}: {e}"
            if type(e).__name__ == "IncompatibleVersionException":
                why += (
                    " (franky-control from PyPI speaks the FR3's robot server version 10; a Panda or older"
                    " firmware needs a franky build for its server version)"
                )
            raise FrankyUnavailable(f"no usable Franka robot at address {address!r}: {why}") from e
        self.connect_time = time.perf_counter() - t0
        self.model = robot_model_of(str(self.robot.model_urdf))
        if self.model is not None and self.model != o.robot.model:
            raise FrankyUnavailable(
                f"the robot at {address!r} is a {self.model}, the configuration says {o.robot.model}: refusing to drive"
                f' it with the other model\'s limits (set [robot] model = "{self.model}")'
            )
        self._full = Limits.of(o.robot.arm, 1.0)  # the hardware's limits, not the planner's speed
        self._max = (
            np.asarray(self.robot.joint_velocity_limit.max, dtype=float),
            np.asarray(self.robot.joint_acceleration_limit.max, dtype=float),
            np.asarray(self.robot.joint_jerk_limit.max, dtype=float),
        )
        self.thresholds: CollisionThresholds = collision_thresholds(o.reflex_margin * o.effective_force_limit)
        self.robot.set_collision_behavior(*self.thresholds.as_lists())
        self.faulted: str | None = None
        self.follow_calls = 0
        self.executed = 0
        self.stops = 0
        self.recoveries = 0
        self.last_cycles: CycleStats | None = None
        self.cycle_log: list[CycleStats] = []

    # ------------------------------------------------------------------ state

    def read_joints(self) -> np.ndarray:
        return np.array(self.robot.current_joint_positions, dtype=float)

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
        """The robot reports its user stop pressed (robot mode ``UserStopped``)."""
        try:
            return bool(self.robot.state.robot_mode == self.franky.RobotMode.UserStopped)
        except Exception:  # no state: the fault at hand is what gets reported
            return False

    def recover(self) -> None:
        """After a fault: franky's ``recover_from_errors`` (libfranka's automatic error recovery); the arm
        stays where it stopped. BackendError when the robot refuses or still reports errors; UserStopped while
        the user stop is pressed (the robot refuses recovery then, and it is the operator's to release)."""
        if self.user_stopped():
            raise UserStopped(
                f"the user stop of the Franka at {self.address!r} is pressed: release it, then recover (reset)"
            )
        try:
            ok = bool(self.robot.recover_from_errors())
        except Exception as e:
            raise BackendError(
                f"error recovery failed on the Franka at {self.address!r}: {type(e).__name__}: {e}"
            ) from e
        if not ok or bool(self.robot.has_errors):
            raise BackendError(f"error recovery failed on the Franka at {self.address!r}: the robot still has errors")
        self.faulted = None
        self.recoveries += 1

    def reset(self) -> None:
        """The operator's reset: the same recovery."""
        self.recover()

    # ------------------------------------------------------------------ motion

    def command_path(self, trajectory: EdgeTrajectory, q_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commands franky will send for ``trajectory`` from the commanded position ``q_start``, at the
        1 kHz sample times, checked against the configured arm's limits: (t, q)."""
        check = self.options.check or TrajectoryCheck()
        t = trajectory.times(check.rate_hz)
        s, sd, sdd, sddd = trajectory.path_parameter(t)
        d = trajectory.q_end - np.asarray(q_start, dtype=float)
        q = q_start + np.outer(s, d)
        qd, qdd, qddd = (np.outer(x, d) for x in (sd, sdd, sddd))
        full = check.limits or self._full
        bad = check_limits(q, qd, qdd, qddd, full, tol=check.limit_tolerance)
        if bad:
            raise TrajectoryError(
                f"command stream to the Franka at {self.address!r} would violate the {full.arm.title}'s limits: "
                f"{'; '.join(bad)}"
            )
        return t, q

    def _wait_at_rest(self) -> Any:
        """The robot state once the commanded velocity and acceleration are at rest (at most ``rest_timeout``)."""
        o, t0 = self.options, time.perf_counter()
        while True:
            s = self.robot.state
            if (
                np.abs(s.dq_d).max() < o.rest_velocity and np.abs(s.ddq_d).max() < o.rest_acceleration
            ) or time.perf_counter() - t0 > self.options.rest_timeout:
                return s
            time.sleep(0.002)

    def follow(self, trajectory: EdgeTrajectory) -> None:
        """Run ``trajectory`` on franky. TrajectoryError: nothing moved. BackendError: the arm stopped (force
        reaction, reflex, control error) or did not reach the end."""
        self.follow_calls += 1
        o, fr = self.options, self.franky
        if self.faulted is not None:
            raise BackendError(f"Franka at {self.address!r} is in fault state ({self.faulted}); call recover() first")
        state = self._wait_at_rest()
        q_meas = np.array(state.q, dtype=float)
        q_cmd = np.array(state.q_d, dtype=float)  # where franky's Ruckig starts
        check = o.check or TrajectoryCheck()
        validate_trajectory(trajectory, q_meas, check)
        # franky starts at the commanded position; an arm a contact held off it (the executor then times
        # the edge from the measured joints) may be up to final_tolerance away: the path from q_d is
        # the segment with that offset blended out along s, and command_path checks exactly that path.
        off = np.abs(q_cmd - trajectory.q_start).max()
        bound = max(check.start_tolerance, o.final_tolerance)
        if off > bound:
            raise TrajectoryError(
                f"the robot's commanded position is {off:.4f} rad from the trajectory's start (tolerance {bound} rad)"
            )
        self.command_path(trajectory, q_cmd)
        if trajectory.duration == 0.0:
            return
        v, a, j = edge_limits(trajectory, q_cmd, self._max)
        self.robot.joint_velocity_limit.set(v.tolist())
        self.robot.joint_acceleration_limit.set(a.tolist())
        self.robot.joint_jerk_limit.set(j.tolist())
        motion = fr.JointWaypointMotion([fr.JointWaypoint(trajectory.q_end.tolist())], relative_dynamics_factor=1.0)
        fired: list[float] = []
        F = o.effective_force_limit
        motion.add_reaction(self._stop_reaction(fired))
        rec: list[tuple[float, float, list[float], list[float]]] = []
        first: list[Any] = []  # the commanded state of the motion's first cycle, which franky starts from
        if o.record_cycles:

            def record(s: Any, dt: Any, rel: Any, ab: Any, c: Any) -> None:
                if not rec:
                    first.append((s.q_d, s.dq_d, s.ddq_d))
                rec.append((rel.to_sec(), dt.to_sec(), c.q, s.q))

            motion.register_callback(record)
        self.executed += 1
        wall0 = time.perf_counter()
        try:
            self.robot.move(motion, asynchronous=True, cutoff_frequency=MAX_CUTOFF_HZ)
            deadline = wall0 + o.motion_timeout + 3.0 * trajectory.duration
            while not self.robot.join_motion(0.05):
                if time.perf_counter() > deadline:
                    self.robot.stop()
                    self.robot.join_motion(2.0)
                    raise TimeoutError(
                        f"the motion had not finished {time.perf_counter() - wall0:.1f} s after its start"
                    )
        except BaseException as e:  # also Ctrl-C: stop the arm, then report
            self.faulted = f"{type(e).__name__}: {e}"
            if isinstance(e, Exception) and self.user_stopped():
                raise UserStopped(
                    f"the user stop was pressed on the Franka at {self.address!r} during a {trajectory.duration:.3f} s "
                    f"edge ({self.faulted}); the arm holds where it is"
                ) from e
            if not isinstance(e, Exception):
                try:
                    self.robot.stop()
                    self.robot.join_motion(2.0)
                except Exception as stop_error:
                    self.faulted += f" (stop() also failed: {stop_error})"
                raise
            raise BackendError(
                f"Franka at {self.address!r} stopped on a {trajectory.duration:.3f} s edge: {self.faulted}"
            ) from e
        finally:
            wall = time.perf_counter() - wall0
            if o.record_cycles:
                self.last_cycles = _cycle_stats(rec, trajectory, q_cmd, wall)
                start = tuple(
                    np.array(x, dtype=float) for x in (first[0] if first else (state.q_d, state.dq_d, state.ddq_d))
                )
                self.last_cycles.start = (start[0], start[1], start[2])
                self.last_cycles.limits = (v, a, j)
                self.last_cycles.start_velocity = float(np.abs(start[1]).max())
                self.last_cycles.start_acceleration = float(np.abs(start[2]).max())
                self.cycle_log.append(self.last_cycles)
        q_end = self._settle()
        # the stop motion ends where the reaction fired, short of q_v (the only way to tell without a callback)
        short = float(np.abs(np.asarray(self.robot.state.q_d, dtype=float) - trajectory.q_end).max())
        if fired or short > 1e-6:
            self.stops += 1
            when = f" {fired[0]:.3f} s into the edge" if fired else f", {short:.4f} rad short of its end"
            self.faulted = f"contact force above {F:g} N{when}: franky's reaction stopped the arm"
            raise BackendError(f"Franka at {self.address!r}: {self.faulted}")
        err = np.abs(q_end - trajectory.q_end)
        if err.max() > o.final_tolerance:
            self.faulted = f"arm ended {err.max():.3f} rad from the trajectory's end (joint {int(err.argmax()) + 1})"
            raise BackendError(f"Franka at {self.address!r}: {self.faulted}")

    def _stop_reaction(self, fired: list[float]) -> Any:
        """franky's reaction that stops the arm (a JointStopMotion) once the hand's force exceeds the
        force limit, or after ``stop_after_s``; with ``record_cycles`` the time it fired goes to ``fired``."""
        o, fr = self.options, self.franky
        F = o.effective_force_limit
        M = fr.Measure
        condition = (M.FORCE_X * M.FORCE_X + M.FORCE_Y * M.FORCE_Y + M.FORCE_Z * M.FORCE_Z) > F * F
        if o.stop_after_s is not None:
            condition = condition | (M.REL_TIME > float(o.stop_after_s))
        reaction = fr.JointPositionReaction(condition, fr.JointStopMotion())
        if o.record_cycles:  # a Python callback would hold up the stop in the control thread until it has the GIL
            reaction.register_callback(lambda s, rel, ab: fired.append(rel.to_sec()))
        return reaction

    def _settle(self) -> np.ndarray:
        """The measured joints once the arm has come within ``settle_tolerance`` of its commanded position
        and below ``rest_velocity`` (or after ``settle_timeout``): a real arm is there when the motion
        ends, franky-sim's PD plant lags by up to 0.1 rad during a motion."""
        o, t0 = self.options, time.perf_counter()
        while True:
            s = self.robot.state
            q = np.array(s.q, dtype=float)
            if (
                np.abs(q - np.asarray(s.q_d)).max() <= o.settle_tolerance and np.abs(s.dq).max() < 10 * o.rest_velocity
            ) or time.perf_counter() - t0 > o.settle_timeout:
                return q
            time.sleep(0.002)


def _cycle_stats(
    rec: list[tuple[float, float, list[float], list[float]]],
    trajectory: EdgeTrajectory,
    q_start: np.ndarray,
    wall: float,
) -> CycleStats:
    if not rec:
        return CycleStats(duration=trajectory.duration, wall=wall, law=trajectory)
    rel = np.array([r[0] for r in rec])
    dt = np.array([r[1] for r in rec])
    cmd = np.array([r[2] for r in rec], dtype=float)
    q = np.array([r[3] for r in rec], dtype=float)
    s = trajectory.path_parameter(rel + 1e-3)[0]
    law = q_start + np.outer(s, trajectory.q_end - q_start)
    steps = np.round(dt[1:] * 1000.0)
    d = trajectory.q_end - q_start
    along = np.clip((cmd - q_start) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    off_path = np.abs(cmd - (q_start + np.outer(along, d))).max(initial=0.0)
    return CycleStats(
        cycles=len(rec),
        missed=int(np.maximum(steps - 1, 0).sum()),
        max_step=float(np.abs(np.diff(cmd, axis=0)).max(initial=0.0)),
        max_tracking=float(np.abs(q[1:] - cmd[:-1]).max(initial=0.0)),
        max_deviation=float(np.abs(cmd - law).max()),
        max_off_path=float(off_path),
        duration=trajectory.duration,
        robot_time=float(rel[-1]),
        wall=wall,
        time_steps=dt,
        commands=cmd,
        law=trajectory,
    )
