"""Replay evaluation: a method's vertex path executed from the initial scene in a fresh simulation.

Every method is judged by the same physics, not by its own model of the world: the path is
rolled out edge by edge in a *new* :class:`MujocoTransitionModel` (contact-free shortcut off,
so every edge is simulated; one process), each edge starting from the arrangement the previous
edge really produced. Replays are not counted as the method's rollouts.

Metrics (all over the realized rollouts):

- ``success``: every edge completed without a failure and the path ends at a goal vertex;
- realized displaced set Y = union of A_e | B_e over the replayed edges (displacement is
  measured from the episode-start arrangement, as in the planner);
- ``realized_risk``: pay-once risk sum_{i in Y} r_i;
- ``direct_count``: |union A_e|; ``cascade_count``: |union B_e minus union A_e| (objects that
  moved only through other objects);
- ``displacement_m``: sum over objects of the straight-line distance between the object's
  origin at the end of the replay and at the start (m). It is an end-state measure: an
  object pushed away and back counts little, which is why the displaced *set* is reported too;
- ``peak_force_n``: the largest robot-object contact force (N) over the replayed edges
  (``edge_peak_forces`` per edge, the failed edge included).

Force-based blocked criterion: a replay with ``RolloutOptions.force_limit = F`` runs the same
physics as one without until the first step whose contact force exceeds F, where it fails. So
``success_at(F)`` = success without a limit and ``peak_force_n <= F``, exactly, from one replay:
the evaluation reports success at the deviation criterion alone and at any force setting.

On a failure the metrics cover the edges replayed up to and including the failed one's
predecessors; ``success`` is False and ``failure`` names the reason.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from casco_robot.objectsets import bits, pay_once_risk
from casco_robot.scene import Scene
from planning.rollout import MujocoTransitionModel, RolloutOptions


@dataclass
class ReplayResult:
    """Outcome of replaying one path (see the module docstring for each metric)."""

    success: bool
    failure: str | None
    edges_replayed: int
    direct: int  # union of A_e (bitmask)
    cascade: int  # union of B_e minus union of A_e (bitmask)
    realized_risk: float
    displacement_m: float
    replay_time_s: float
    final_positions: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    peak_force_n: float = 0.0  # largest robot-object contact force over the replayed edges (N)
    edge_peak_forces: list = field(default_factory=list)  # per replayed edge, the failed one included (N)

    @property
    def displaced(self) -> int:
        return self.direct | self.cascade

    @property
    def direct_count(self) -> int:
        return len(bits(self.direct))

    @property
    def cascade_count(self) -> int:
        return len(bits(self.cascade))

    def success_at(self, force_limit: float | None) -> bool:
        """Success had the replay run with ``RolloutOptions.force_limit = force_limit`` (None = no force criterion)."""
        return self.success and (force_limit is None or self.peak_force_n <= force_limit)


def replay_path(
    scene: Scene,
    vertex_configs: np.ndarray,
    path: list[int],
    risks: np.ndarray,
    goals: list[int] | None = None,
    options: RolloutOptions | None = None,
) -> ReplayResult:
    """Replay ``path`` (roadmap vertex indices into ``vertex_configs``) from ``scene``'s arrangement.

    An empty path is a failure ("no path"). ``goals`` (vertex indices), when given, must contain
    the last vertex for a success.
    """
    t0 = time.perf_counter()
    risks = np.asarray(risks, dtype=float)
    x0 = scene.arrangement()
    if len(path) == 0:
        return ReplayResult(False, "no path", 0, 0, 0, 0.0, 0.0, time.perf_counter() - t0, x0.positions.copy())
    opts = replace(options or RolloutOptions(), shortcut=False, workers=1)
    model = MujocoTransitionModel(scene, vertex_configs, opts, start_arrangement=x0)
    try:
        x = x0
        direct = cascade = 0
        failure = None
        done = 0
        forces = []
        for u, v in zip(path[:-1], path[1:]):
            t = model.simulate(x, (int(u), int(v)))
            forces.append(float(t.peak_force))
            if not t.ok:
                failure = t.failure
                break
            assert t.arrangement is not None, "a transition that did not fail has its successor"
            direct |= t.direct
            cascade |= t.cascade
            x = t.arrangement
            done += 1
    finally:
        model.close()
    if failure is None and goals is not None and int(path[-1]) not in {int(g) for g in goals}:
        failure = "not at goal"
    cascade &= ~direct
    displaced = direct | cascade
    risk = pay_once_risk(displaced, risks.tolist())
    disp = float(np.linalg.norm(x.positions - x0.positions, axis=1).sum())
    return ReplayResult(
        failure is None,
        failure,
        done,
        direct,
        cascade,
        risk,
        disp,
        time.perf_counter() - t0,
        x.positions.copy(),
        max(forces, default=0.0),
        forces,
    )
