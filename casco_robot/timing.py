"""The one time law for a roadmap edge, shared by the planner's simulator and the executor.

An edge is the straight joint-space segment q(s) = q_u + s (q_v - q_u), s in [0, 1]. Ruckig
times the scalar s from rest to rest with limits v_s = min_i v_i / |dq_i| (likewise for
acceleration and jerk), so every joint stays within its scaled limit and the executed path is
exactly the segment the roadmap collision-checked (a per-joint time-synchronised profile would
bend the path away from it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.errors import TrajectoryError
from casco_robot.robot import A_MAX, J_MAX, Q_MAX, Q_MIN, V_MAX


@dataclass(frozen=True)
class Limits:
    """Joint limits scaled by a speed factor in (0, 1] (velocity by f, acceleration by f^2, jerk by f^3)."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray

    @staticmethod
    def panda(speed_factor: float = 0.5) -> Limits:
        """The Panda's velocity, acceleration and jerk limits scaled by ``speed_factor`` (f, f^2, f^3)."""
        if not 0.0 < speed_factor <= 1.0:
            raise TrajectoryError(f"speed factor must lie in (0, 1], got {speed_factor}")
        f = float(speed_factor)
        return Limits(V_MAX * f, A_MAX * f * f, J_MAX * f**3)


class EdgeTrajectory:
    """Rest-to-rest timed motion along one edge. Sample it at any times or any rate."""

    def __init__(self, q_start: ArrayLike, q_end: ArrayLike, limits: Limits) -> None:
        import ruckig

        self.q_start = np.array(q_start, dtype=float)
        self.q_end = np.array(q_end, dtype=float)
        self.limits = limits
        if self.q_start.shape != (7,) or self.q_end.shape != (7,):
            raise TrajectoryError(f"edge endpoints must be 7-vectors, got {self.q_start.shape} and {self.q_end.shape}")
        for name, q in (("start", self.q_start), ("end", self.q_end)):
            if np.any(q < Q_MIN - 1e-9) or np.any(q > Q_MAX + 1e-9):
                bad = np.nonzero((q < Q_MIN - 1e-9) | (q > Q_MAX + 1e-9))[0]
                raise TrajectoryError(
                    f"edge {name} configuration outside the joint limits at joints {(bad + 1).tolist()}: {q[bad].round(4).tolist()}"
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


def time_edge(q_start: ArrayLike, q_end: ArrayLike, speed_factor: float = 0.5) -> EdgeTrajectory:
    """Time the straight edge q_start -> q_end under the Panda limits scaled by ``speed_factor``."""
    return EdgeTrajectory(q_start, q_end, Limits.panda(speed_factor))


def check_limits(
    q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, qddd: np.ndarray | None, limits: Limits, tol: float = 1e-6
) -> list[str]:
    """Violations of position/velocity/acceleration/jerk limits in sampled trajectories (empty list = within limits)."""
    out: list[str] = []
    if np.any(q < Q_MIN - tol) or np.any(q > Q_MAX + tol):
        out.append("position")
    checks = [("velocity", qd, limits.velocity), ("acceleration", qdd, limits.acceleration)]
    if qddd is not None:
        checks.append(("jerk", qddd, limits.jerk))
    for name, x, lim in checks:
        ratio = np.max(np.abs(x) / lim, axis=0)
        if np.any(ratio > 1.0 + tol):
            j = int(np.argmax(ratio))
            out.append(f"{name} (joint {j + 1} reaches {ratio[j]:.3f} of its limit)")
    return out
