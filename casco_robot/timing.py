"""The one time law for a roadmap edge, shared by the planner's simulator and the executor.

An edge is the straight joint-space segment q(s) = q_u + s (q_v - q_u), s in [0, 1]. Ruckig
times the scalar s from rest to rest with limits v_s = min_i v_i / |dq_i| (likewise for
acceleration and jerk), so every joint stays within its scaled limit and the executed path is
exactly the segment the roadmap collision-checked (a per-joint time-synchronised profile would
bend the path away from it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.errors import TrajectoryError
from casco_robot.robot_settings import PANDA, ArmLimits


@dataclass(frozen=True)
class Limits:
    """Joint limits scaled by a speed factor in (0, 1] (velocity by f, acceleration by f^2, jerk by f^3),
    with the arm's joint ranges (``q_min``, ``q_max``, not scaled) and its model (``arm``)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    arm: ArmLimits = field(default=PANDA)

    @property
    def q_min(self) -> np.ndarray:
        return np.asarray(self.arm.q_min)

    @property
    def q_max(self) -> np.ndarray:
        return np.asarray(self.arm.q_max)

    @staticmethod
    def of(arm: ArmLimits, speed_factor: float = 0.5) -> Limits:
        """``arm``'s velocity, acceleration and jerk limits scaled by ``speed_factor`` (f, f^2, f^3)."""
        if not 0.0 < speed_factor <= 1.0:
            raise TrajectoryError(f"speed factor must lie in (0, 1], got {speed_factor}")
        f = float(speed_factor)
        v, a, j = (np.asarray(x, dtype=float) for x in (arm.v_max, arm.a_max, arm.j_max))
        return Limits(v * f, a * f * f, j * f**3, arm)

    @staticmethod
    def panda(speed_factor: float = 0.5) -> Limits:
        """The Panda's limits scaled by ``speed_factor``."""
        return Limits.of(PANDA, speed_factor)


class EdgeTrajectory:
    """Rest-to-rest timed motion along one edge. Sample it at any times or any rate."""

    def __init__(self, q_start: ArrayLike, q_end: ArrayLike, limits: Limits) -> None:
        import ruckig

        self.q_start = np.array(q_start, dtype=float)
        self.q_end = np.array(q_end, dtype=float)
        self.limits = limits
        if self.q_start.shape != (7,) or self.q_end.shape != (7,):
            raise TrajectoryError(f"edge endpoints must be 7-vectors, got {self.q_start.shape} and {self.q_end.shape}")
        lo, hi = limits.q_min, limits.q_max
        for name, q in (("start", self.q_start), ("end", self.q_end)):
            if np.any(q < lo - 1e-9) or np.any(q > hi + 1e-9):
                bad = np.nonzero((q < lo - 1e-9) | (q > hi + 1e-9))[0]
                raise TrajectoryError(
                    f"edge {name} configuration outside the {limits.arm.title}'s joint limits at joints "
                    f"{(bad + 1).tolist()}: {q[bad].round(4).tolist()}"
                )
        self.delta = self.q_end - self.q_start
        span = np.abs(self.delta)
        self._traj: Any = None  # the Ruckig trajectory of s; None for a zero-length edge
        if span.max() < 1e-12:
            self.duration = 0.0
            self._phase_ends = np.zeros(0)
            self._phase_jerk = np.zeros(0)
            return
        moving = span > 1e-12
        vs = float(np.min(limits.velocity[moving] / span[moving]))
        as_ = float(np.min(limits.acceleration[moving] / span[moving]))
        js = float(np.min(limits.jerk[moving] / span[moving]))
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
        # A hair under the limit so that floating-point rounding of the profile never exceeds it.
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vs * (1 - 1e-9)], [as_ * (1 - 1e-9)], [js * (1 - 1e-9)]
        traj = ruckig.Trajectory(1)
        result = ruckig.Ruckig(1).calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise TrajectoryError(f"Ruckig could not time the edge: {result}")
        self._traj = traj
        self.duration = float(traj.duration)
        prof = traj.profiles[0][0]
        self._phase_ends = np.cumsum(np.asarray(prof.t, dtype=float))
        self._phase_jerk = np.asarray(prof.j, dtype=float)

    def path_parameter(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """s, ds/dt, d2s/dt2, d3s/dt3 at times ``t`` (clamped to [0, duration])."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        s, sd, sdd, sddd = (np.zeros_like(t) for _ in range(4))
        if self._traj is None:
            s[:] = 1.0
            return s, sd, sdd, sddd
        tc = np.clip(t, 0.0, self.duration)
        at = self._traj.at_time
        for k, tk in enumerate(tc):
            p, v, a = at(float(tk))
            s[k], sd[k], sdd[k] = p[0], v[0], a[0]
        phase = np.searchsorted(self._phase_ends, tc, side="right")
        inside = (phase < len(self._phase_jerk)) & (t < self.duration)
        sddd[inside] = self._phase_jerk[phase[inside]]
        return s, sd, sdd, sddd

    def sample(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions, velocities, accelerations and jerks at times ``t``: arrays of shape (len(t), 7)."""
        s, sd, sdd, sddd = self.path_parameter(t)
        d = self.delta
        return self.q_start + np.outer(s, d), np.outer(sd, d), np.outer(sdd, d), np.outer(sddd, d)

    def times(self, rate_hz: float) -> np.ndarray:
        """Sample times at ``rate_hz`` from 0 through the end (the final sample is exactly ``duration``)."""
        n = int(np.floor(self.duration * rate_hz + 1e-9))
        t = np.arange(n + 1) / rate_hz
        if t[-1] < self.duration:
            t = np.append(t, self.duration)
        return t

    def sample_rate(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Times at ``rate_hz`` and the trajectory's samples there: (t, q, qd, qdd, qddd)."""
        t = self.times(rate_hz)
        return (t, *self.sample(t))


def time_edge(
    q_start: ArrayLike, q_end: ArrayLike, speed_factor: float = 0.5, arm: ArmLimits = PANDA
) -> EdgeTrajectory:
    """Time the straight edge q_start -> q_end under ``arm``'s limits scaled by ``speed_factor``.

    An arm whose velocity limit depends on the position (the FR3: near a range end it must be able to
    stop in time, which libfranka's rate limiter enforces) is checked at 1 kHz; where the scaled law
    exceeds that limit the edge is timed slower, by the largest excess, until it holds."""
    traj = EdgeTrajectory(q_start, q_end, Limits.of(arm, speed_factor))
    if arm.decel is None or traj.duration == 0.0:
        return traj
    f = float(speed_factor)
    for _ in range(12):
        excess = position_velocity_excess(traj, arm)
        if excess <= 1.0:
            return traj
        if not np.isfinite(excess):
            raise TrajectoryError(
                f"edge moves a joint towards a range end it is already too close to for the {arm.title} to stop "
                "(its position-based velocity limit is 0 there)"
            )
        f = f / (excess * 1.01)
        traj = EdgeTrajectory(q_start, q_end, Limits.of(arm, f))
    raise TrajectoryError(f"edge cannot be timed within the {arm.title}'s position-based velocity limits")


def position_velocity_excess(traj: EdgeTrajectory, arm: ArmLimits, rate_hz: float = 1000.0) -> float:
    """Largest ratio of a joint's speed to ``arm``'s position-based velocity limit along ``traj``
    sampled at ``rate_hz`` (<= 1: within)."""
    _, q, qd, _, _ = traj.sample_rate(rate_hz)
    return velocity_excess(q, qd, arm)


def velocity_excess(q: np.ndarray, qd: np.ndarray, arm: ArmLimits) -> float:
    """Largest ratio of a joint's speed to ``arm``'s (position-based) velocity limit over the samples
    (``q``, ``qd``: (n, 7)); a joint that moves where its limit is 0 counts as infinite."""
    lo, hi = arm.velocity_bounds(q)
    bound = np.where(qd >= 0, hi, -lo)
    speed = np.abs(qd)
    moving = speed > 1e-12
    if not moving.any():
        return 0.0
    with np.errstate(divide="ignore"):
        ratio = np.where(moving, speed / np.maximum(bound, 0.0), 0.0)
    return float(ratio.max())


def check_limits(
    q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray | None, limits: Limits, tol: float = 1e-6
) -> list[str]:
    """Violations of position/velocity/acceleration/jerk limits in sampled trajectories (empty list = within
    limits); for an arm with a position-based velocity limit (the FR3) that limit too, when the rest hold."""
    out: list[str] = []
    outside = np.nonzero(((q < limits.q_min - tol) | (q > limits.q_max + tol)).reshape(-1, 7).any(axis=0))[0]
    if len(outside):
        out.append(f"position (joints {(outside + 1).tolist()})")
    checks = [("velocity", qd, limits.velocity), ("acceleration", qdd, limits.acceleration)]
    if qddd is not None:
        checks.append(("jerk", qddd, limits.jerk))
    for name, x, lim in checks:
        ratio = np.max(np.abs(x) / lim, axis=0)
        if np.any(ratio > 1.0 + tol):
            j = int(np.argmax(ratio))
            out.append(f"{name} (joint {j + 1} reaches {ratio[j]:.3f} of its limit)")
    if not out and limits.arm.decel is not None:  # the FR3's limit near its range ends (libfranka's rate limiter)
        excess = velocity_excess(q.reshape(-1, 7), qd.reshape(-1, 7), limits.arm)
        if excess > 1.0 + tol:
            out.append(f"position-based velocity (up to {excess:.3f} of it)")
    return out
