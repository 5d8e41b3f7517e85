"""Settings and counters of the MuJoCo transition model (planning/rollout.py).

``RolloutOptions`` holds every threshold a rollout decides by (lengths in m, angles in rad, times
in s) and checks its own ranges (``validate``); ``RolloutStats`` the counters a model and its
rollout threads write; ``RolloutError`` is the error of bad input to the model. All three are
importable from :mod:`planning.rollout` too.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.world import PhysicsOptions


def default_threads() -> int:
    """``RolloutOptions.workers`` by default: 2 rollout threads (the caller's and one more) where this
    process may run on at least two CPUs, else 1. More threads gain little: the search rarely has more
    than two likely transitions ahead (see docs/transition.md#planning-time-with-rollout-threads)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    return 2 if n >= 2 else 1


class RolloutError(CascoError):
    """Bad input to the transition model (unknown vertex, wrong arrangement size, bad option)."""


@dataclass
class RolloutOptions:
    """Settings of the MuJoCo transition model. Lengths in m, angles in rad, times in s."""

    speed_factor: float = 0.5  # Ruckig limits scale of the edge time law (same as the executor's)
    position_tolerance: float = 0.01  # displaced: origin farther than this from its episode-start position
    rotation_tolerance: float = float(np.radians(10.0))  # ... or rotated more than this
    snap_position: float = 5e-4  # moved less than this (and less than snap_rotation): keep the exact pose
    snap_rotation: float = float(np.radians(0.5))
    blocked_deviation: float = (
        0.02  # any robot point this far off its commanded place for blocked_duration -> "blocked"
    )
    # An impact transient is not a stopped arm: it deflects the arm beyond 2 cm for a moment and the arm then
    # pushes; a held arm stays deflected (see docs/transition.md#blocked--the-arm-is-really-stopped)
    blocked_duration: float = 0.2  # s the deviation must stay above blocked_deviation
    blocked_peak: float = 0.06  # beyond this, blocked at once (no transient is that large)
    force_limit: float | None = (
        None  # N; a robot-object contact force above this -> "blocked" (the Franka's reflex); None = off
    )
    # see docs/measurements.md#free-arm-tracking-and-contact-slack for both
    free_deviation: float = 0.002  # bound on the deviation of the freely moving arm (shortcut margin term)
    contact_slack: float = (
        0.005  # geometric robot-object penetration soft contacts may reach (certain-displacement shrink)
    )
    # Higher rest speeds are cheaper but break the contact-free shortcut (an object called at rest while still
    # moving kept moving on the next edge): see docs/transition.md#making-the-settle-phase-cheap
    settle_linear_speed: float = 0.002  # m/s, every object below this ...
    settle_angular_speed: float = 0.05  # rad/s ... and this ...
    settle_window: float = 0.1  # ... for this long after the edge ends = settled
    # ... or no object has moved beyond the snap thresholds for this long: a can rocking in its contacts is at
    # rest although never below the speeds (see docs/transition.md#rollouts-run-until-the-scene-is-at-rest)
    settle_still_window: float = 0.5
    # The robot holds q_v until every object is at rest, however long that takes; the cap is a safety net
    # (a rollout that hits it is "unsettled" and names the objects still moving; see
    # docs/measurements.md#the-settle-cap)
    settle_cap: float = 20.0
    # Physics step once the arm has stopped (settle phase, from 50 ms after the edge's end); None = the
    # physics timestep. The held arm and resting objects stay stable at 4 ms, at the same verdicts for less
    # CPU (see docs/transition.md#making-the-settle-phase-cheap, also for the noslip iterations).
    settle_timestep: float | None = 0.004
    settle_noslip_iterations: int = 0  # MuJoCo noslip iterations in the settle phase (end creep sooner; off)
    fall_drop: float = 0.02  # lowest point this far below its episode-start value -> "fell_off_support"
    check_interval: int = 25  # physics steps between vectorised checks
    shortcut: bool = True  # answer contact-free edges without physics
    shortcut_clearance: float = 0.005  # extra clearance of the shortcut beyond sampling and deviation terms
    skip_free_prefix: bool = (
        True  # start the physics where the sweep first comes within the shortcut margin of an object
    )
    sweep_resolution: float = 0.01  # max motion of any robot point between two sweep checks
    feedforward: bool = True  # inverse-dynamics and velocity feed-forward through the position targets
    # Ensemble verdict: the edge is rolled out from X and from ``ensemble - 1`` nudged copies of X (every
    # object shifted up to ``ensemble_shift`` and turned up to ``ensemble_turn`` about the vertical, seeded
    # by (X, e), so deterministic); A and B are the unions, failure the majority's. 1 = off (one rollout).
    ensemble: int = 1
    # "union": A and B are the unions over the members, failure the majority's; "mode": the members' most
    # frequent verdict (A, B, failure), ties to the earliest member, X' from a member that gave it
    ensemble_vote: str = "union"
    ensemble_shift: float = 0.001
    ensemble_turn: float = float(np.radians(1.0))
    # threads the physics runs in, the calling one included (planning/speculation.py; 1 = no threads): 2 where this
    # process may use two cores; speculation pauses by itself while other work takes the cores
    workers: int = field(default_factory=lambda: default_threads())
    cache_size: int = 4096  # edges whose trajectory and sweep are kept
    physics: PhysicsOptions = field(default_factory=PhysicsOptions)

    def validate(self) -> None:
        """Raise RolloutError naming the first option outside its range."""
        positive = (
            "speed_factor",
            "position_tolerance",
            "rotation_tolerance",
            "blocked_deviation",
            "blocked_duration",
            "blocked_peak",
            "settle_window",
            "settle_still_window",
            "settle_cap",
            "sweep_resolution",
            "fall_drop",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise RolloutError(f"RolloutOptions.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.speed_factor <= 1:
            raise RolloutError(f"RolloutOptions.speed_factor must lie in (0, 1], got {self.speed_factor!r}")
        if self.snap_position >= self.position_tolerance:
            raise RolloutError(
                f"RolloutOptions.snap_position {self.snap_position!r} must be below position_tolerance {self.position_tolerance!r}"
            )
        if self.snap_rotation >= self.rotation_tolerance:
            raise RolloutError(
                f"RolloutOptions.snap_rotation {self.snap_rotation!r} must be below rotation_tolerance {self.rotation_tolerance!r}"
            )
        if self.blocked_peak < self.blocked_deviation:
            raise RolloutError(
                f"RolloutOptions.blocked_peak {self.blocked_peak!r} must be >= blocked_deviation {self.blocked_deviation!r}"
            )
        if self.force_limit is not None and not self.force_limit > 0:
            raise RolloutError(f"RolloutOptions.force_limit must be > 0 N or None, got {self.force_limit!r}")
        if self.settle_timestep is not None and not self.settle_timestep > 0:
            raise RolloutError(f"RolloutOptions.settle_timestep must be > 0 s or None, got {self.settle_timestep!r}")
        if isinstance(self.ensemble, bool) or int(self.ensemble) != self.ensemble or self.ensemble < 1:
            raise RolloutError(f"RolloutOptions.ensemble must be an integer >= 1, got {self.ensemble!r}")
        if self.ensemble_vote not in ("union", "mode"):
            raise RolloutError(f"RolloutOptions.ensemble_vote must be 'union' or 'mode', got {self.ensemble_vote!r}")
        if not (self.ensemble_shift >= 0 and self.ensemble_turn >= 0):
            raise RolloutError(
                f"RolloutOptions.ensemble_shift and ensemble_turn must be >= 0, got {self.ensemble_shift!r}, {self.ensemble_turn!r}"
            )
        if self.check_interval < 1 or self.workers < 1:
            raise RolloutError(
                f"RolloutOptions.check_interval and workers must be >= 1, got {self.check_interval}, {self.workers}"
            )
        # Margins the contact-free shortcut and the certain-displacement shrink add: negative would make them unsound.
        for name in ("free_deviation", "contact_slack", "shortcut_clearance", "snap_position", "snap_rotation"):
            if not getattr(self, name) >= 0:
                raise RolloutError(f"RolloutOptions.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("settle_linear_speed", "settle_angular_speed"):
            if not getattr(self, name) > 0:
                raise RolloutError(f"RolloutOptions.{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def max_deviation(self) -> float:
        """Robot deviation (any point) the certain-displacement shrink covers. A transient beyond it is
        forgiven only when no certain-labelled object slipped past undisplaced (``_rollout``), so the
        labels stay sound with the tight bound."""
        return self.blocked_deviation


@dataclass
class RolloutStats:
    """Counters of the transition model (the planner's cost is counted in ``rollouts``)."""

    rollouts: int = 0  # physics rollouts run
    shortcuts: int = 0  # evaluations answered by the contact-free shortcut (no physics)
    shortcut_checks: int = 0  # shortcut tests run (served or not)
    physics_steps: int = 0
    skipped_steps: int = 0  # free-prefix steps not simulated (skip_free_prefix)
    simulation_time: float = 0.0  # wall s inside physics rollouts
    simulation_cpu_time: float = 0.0  # CPU s of the simulating process(es) inside physics rollouts
    shortcut_time: float = 0.0  # wall s inside shortcut tests
    failures: dict = field(default_factory=dict)  # reason -> count
    max_free_deviation: float = 0.0  # largest robot deviation seen before any robot-object contact
    max_penetration: float = (
        0.0  # deepest robot-object penetration in a transition that did not fail nor start in contact
    )
    settle_steps: int = 0  # physics steps after the edge's duration (the robot holding q_v), part of physics_steps
    settle_time: float = 0.0  # simulated s after the edge's duration, summed over rollouts
    max_peak_force: float = 0.0  # largest robot-object contact force (N) seen in any rollout
    speculative: int = 0  # speculative rollouts run (by a rollout thread or a waiting caller), part of rollouts
    speculative_used: int = 0  # ... whose result a request took (the others were wasted work)
    speculative_cancelled: int = 0  # speculative rollouts stopped unfinished (the search ended), not in rollouts

    def add(self, other: RolloutStats) -> None:
        """Accumulate another model's counters (a worker's) into these."""
        for name in (
            "rollouts",
            "shortcuts",
            "shortcut_checks",
            "physics_steps",
            "skipped_steps",
            "simulation_time",
            "simulation_cpu_time",
            "shortcut_time",
            "settle_steps",
            "settle_time",
            "speculative",
            "speculative_used",
            "speculative_cancelled",
        ):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for k, v in other.failures.items():
            self.failures[k] = self.failures.get(k, 0) + v
        self.max_free_deviation = max(self.max_free_deviation, other.max_free_deviation)
        self.max_penetration = max(self.max_penetration, other.max_penetration)
        self.max_peak_force = max(self.max_peak_force, other.max_peak_force)
