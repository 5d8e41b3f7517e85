"""The static baselines in the reality gap (``casco-robot bench gap``): a static path's prediction is its
rollout in the belief's physics (:func:`predict`), and its closed-loop replans re-solve its MCR on labels at
the observed arrangement (:class:`StaticReplanner`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from casco_robot.objectsets import bits
from casco_robot.scene import Arrangement
from execution.executor import Plan


def predict(
    planner: Any, path: list[int], start: Arrangement
) -> tuple[list[Arrangement], list[int], list[int], str | None]:
    """A path rolled out in the belief's physics: arrangements and A/B per edge; after a failed edge
    the arrangement is held and nothing is predicted displaced."""
    x, xs, direct, cascade, failure = start, [], [], [], None
    for u, v in zip(path[:-1], path[1:]):
        if failure is None:
            t = planner.model.simulate(x, (int(u), int(v)))
            if t.ok:
                x = t.arrangement
                xs.append(x)
                direct.append(int(t.direct))
                cascade.append(int(t.cascade) & ~int(t.direct))
                continue
            failure = str(t.failure)
        xs.append(x)
        direct.append(0)
        cascade.append(0)
    return xs, direct, cascade, failure


class StaticReplanner:
    """The executor's replan callable for a static baseline: its MCR from the current vertex on labels at
    the observed arrangement, objects already paid (and vanished ones, which are paid) at weight 0,
    blocked edges left out; the new path's predictions are the belief's rollouts from there."""

    def __init__(self, planner: Any, method: str):
        self.planner = planner
        self.method = method
        self.calls = 0

    def __call__(
        self, vertex: int, observed: Arrangement, paid: int, absent: int = 0, blocked: Sequence[tuple[int, int]] = ()
    ) -> Plan | None:
        from planning.baselines import StaticLabels
        from planning.static_mcr import solve_mcr

        self.calls += 1
        p = self.planner
        labels = StaticLabels(p, observed)
        weights = np.ones(len(p.risks)) if self.method == "uniform_mcr" else np.asarray(p.risks, dtype=float).copy()
        for i in bits(paid | absent):
            weights[i] = 0.0
        stop = {(int(u), int(v)) for u, v in blocked}
        res = solve_mcr(
            p.graph.neighbors,
            labels,
            weights,
            int(vertex),
            [int(g) for g in p.roadmap.goals],
            p.roadmap.edge_length,
            blocked=(lambda u, v: (u, v) in stop) if stop else None,
        )
        if not res.path:
            return None
        xs, direct, cascade, _ = predict(p, list(res.path), observed)
        return Plan(list(res.path), p.roadmap.configs, xs, direct, cascade, float(res.cost))
