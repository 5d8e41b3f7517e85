"""The one robot-backend protocol and the trajectory check every backend runs before moving.

A backend is whatever stands in for the robot during execution: the simulated world
(:mod:`execution.sim_backend`) or a real Franka (:mod:`execution.franka_backend`). The executor
only talks to this protocol. Every trajectory any backend accepts has first passed
:func:`validate_trajectory`: sampled at the control rate (1 kHz, the Franka's), it stays inside
the Panda's position, velocity, acceleration and jerk limits and starts at rest where the
robot is. A trajectory that fails is refused with :class:`TrajectoryError` before anything moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from casco_robot.errors import CascoError, TrajectoryError
from casco_robot.robot_settings import PANDA, ArmLimits
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory, Limits, check_limits, time_edge

CONTROL_RATE_HZ = 1000.0  # libfranka's control loop


class BackendError(CascoError):
    """The robot (or its stand-in) faulted or refused to move. After one, a backend accepts no motion until reset."""


class UserStopped(BackendError):
    """The operator pressed the user stop (the external activation device). Unlike a reflex this is a
    decision, not a fault: nothing recovers it automatically, the run ends and says so."""


@dataclass(frozen=True)
class TrajectoryCheck:
    """Settings of :func:`validate_trajectory`.

    ``limits``: the limits checked against; None = the full (speed factor 1) limits of the arm the
    trajectory was timed for (the robot section's model), since a backend guards the hardware, not
    the planner's chosen speed; an arm with a position-based velocity limit (the FR3) is checked
    against that too.
    ``start_tolerance``: largest allowed distance (rad, per joint) between the trajectory's first
    sample and the measured joints; a larger jump would be a step command.
    ``rest_tolerance``: largest joint speed (rad/s) at the first sample; edges start at rest.
    """

    limits: Limits | None = None
    rate_hz: float = CONTROL_RATE_HZ
    start_tolerance: float = 5e-3
    rest_tolerance: float = 1e-6
    limit_tolerance: float = 1e-6


def validate_trajectory(
    trajectory: EdgeTrajectory, q_current: np.ndarray, check: TrajectoryCheck | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sample ``trajectory`` at the control rate and check it against the limits and the current joints.

    Returns the samples ``(t, q, qd, qdd, qddd)`` (the backend streams exactly these). Raises
    TrajectoryError naming every violated limit, or the joints whose start is off, when the
    trajectory must not be sent.
    """
    c = check or TrajectoryCheck()
    arm: ArmLimits = getattr(getattr(trajectory, "limits", None), "arm", PANDA)
    limits = c.limits or Limits.of(arm, 1.0)
    duration = float(getattr(trajectory, "duration", np.nan))
    if not np.isfinite(duration) or duration < 0.0:
        raise TrajectoryError(f"trajectory duration must be finite and >= 0, got {duration}")
    t = trajectory.times(c.rate_hz)
    q, qd, qdd, qddd = trajectory.sample(t)
    if not all(np.all(np.isfinite(x)) for x in (q, qd, qdd, qddd)):
        raise TrajectoryError("trajectory samples contain NaN or infinite values")
    q_current = np.asarray(q_current, dtype=float)
    if q_current.shape != (7,):
        raise TrajectoryError(f"current joints must be a 7-vector, got shape {q_current.shape}")
    off = np.abs(q[0] - q_current)
    if np.any(off > c.start_tolerance):
        bad = np.nonzero(off > c.start_tolerance)[0]
        raise TrajectoryError(
            f"trajectory starts {off.max():.4f} rad away from the current joints (joints {(bad + 1).tolist()}, tolerance {c.start_tolerance} rad); refusing a step command"
        )
    if np.any(np.abs(qd[0]) > c.rest_tolerance):
        raise TrajectoryError(f"trajectory does not start at rest (|qd| up to {np.abs(qd[0]).max():.3g} rad/s)")
    violations = check_limits(q, qd, qdd, qddd, limits, tol=c.limit_tolerance)
    if violations:
        raise TrajectoryError(
            f"trajectory of {duration:.3f} s sampled at {c.rate_hz:g} Hz violates the {limits.arm.title} limits: "
            f"{'; '.join(violations)}"
        )
    return t, q, qd, qdd, qddd


@runtime_checkable
class RobotBackend(Protocol):
    """What the executor needs from a robot. ``follow`` blocks until the motion is done."""

    def read_joints(self) -> np.ndarray:
        """Measured arm joint positions (7,), rad."""
        ...

    def follow(self, trajectory: EdgeTrajectory) -> None:
        """Validate then execute ``trajectory``; raise TrajectoryError (nothing moved) or BackendError (fault)."""
        ...

    def stop(self) -> None:
        """Bring the arm to rest where it is. Safe to call at any time, also after a fault."""
        ...

    def observe_arrangement(self) -> Arrangement | None:
        """The current object arrangement, or None when the backend cannot see the objects."""
        ...

    def move_to(self, q: np.ndarray, speed_factor: float = 0.2) -> None:
        """Go to ``q`` along the straight joint segment from the current joints, timed by the shared law."""
        ...


def move_to(backend: RobotBackend, q: np.ndarray, speed_factor: float = 0.2, arm: ArmLimits = PANDA) -> EdgeTrajectory:
    """The shared implementation of ``move_to``: time the segment from the measured joints to ``q`` under
    ``arm``'s limits and follow it."""
    trajectory = time_edge(backend.read_joints(), np.asarray(q, dtype=float), speed_factor, arm)
    backend.follow(trajectory)
    return trajectory
