"""The executor's replan callable on a :class:`planning.planner.Planner`.

``PlannerReplanner(planner)(vertex, observed, paid, absent=0, blocked=())`` answers the
executor's replans (:mod:`execution.executor`) with the episode's planner and converts the result
into an executor :class:`~execution.executor.Plan`.

What the planner's scene holds for a lost object: a *vanished* object (``absent``: the camera sees
past the place it should be, and it was not found elsewhere) is left out of the scene of the
replan. Its pose is only the prior's (the prediction), a ghost: kept there, the rollouts would
charge cascades it cannot cause and report blocks it cannot make, and no other pose is known. It
stays in the paid set, so under pay-once semantics leaving it out changes no cost the plan
could owe for it. An object that *fell* has an observed pose and stays there. A replan with
objects left out runs on a planner of the scene without them (the same roadmap, the episode
start X0 of the others, built once per set of absent objects); its masks and arrangements are
mapped back to the full scene, with each absent object held at its observed (prior) pose, so the
executor's discrepancy check stays quiet on it until the camera finds it somewhere else.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from casco_robot.objectsets import names_of
from casco_robot.scene import Arrangement
from execution.executor import Plan
from planning.planner import Planner, PlanningError, PlanResult


def execution_plan(plan_result: PlanResult) -> Plan:
    """The executor's Plan of a planner's PlanResult."""
    res = plan_result.search
    return Plan(res.path, plan_result.roadmap.configs, res.arrangements, res.direct, res.cascade, res.cost)


def _compress(mask: int, keep: list[int]) -> int:
    return sum(1 << j for j, i in enumerate(keep) if mask >> i & 1)


def _expand(mask: int, keep: list[int]) -> int:
    return sum(1 << i for j, i in enumerate(keep) if mask >> j & 1)


class PlannerReplanner:
    """Replans with ``planner`` (see the module docstring). ``calls`` records (vertex, observed, paid,
    absent, blocked, PlanResult) per call; ``on_replan(vertex)`` is called first (logging)."""

    def __init__(self, planner: Planner, on_replan: Callable[[int], object] | None = None) -> None:
        self.planner = planner
        self.on_replan = on_replan
        self.calls: list[tuple] = []
        self._reduced: dict[int, Planner] = {}

    def __call__(
        self,
        vertex: int,
        observed: Arrangement,
        paid: int,
        absent: int = 0,
        blocked: Sequence[tuple[int, int]] = (),
    ) -> Plan | None:
        if self.on_replan is not None:
            self.on_replan(vertex)
        scene = self.planner.scene
        n = len(scene.objects)
        absent &= (1 << n) - 1
        if not absent:
            res = self.planner.replan(vertex, observed, paid, blocked=blocked)
            self.calls.append((vertex, observed, paid, 0, tuple(blocked), res))
            return execution_plan(res) if res.found else None
        goal = scene.goal
        target = goal.target if goal is not None and goal.kind == "object" else None
        if target is not None and absent >> scene.object_index(target) & 1:
            raise PlanningError(
                f"the target {target!r} vanished from the camera's view; there is nothing to reach "
                f"(also lost: {names_of(absent & ~(1 << scene.object_index(target)), scene.object_names)})"
            )
        keep = [i for i in range(n) if not absent >> i & 1]
        sub = self._planner_without(absent, keep)
        x = Arrangement(observed.positions[keep], observed.quaternions[keep])
        res = sub.replan(vertex, x, _compress(paid, keep), blocked=blocked)
        self.calls.append((vertex, observed, paid, absent, tuple(blocked), res))
        if not res.found:
            return None
        s = res.search
        arrangements = []
        for xs in s.arrangements:
            pos, quat = observed.positions.copy(), observed.quaternions.copy()
            pos[keep], quat[keep] = xs.positions, xs.quaternions
            arrangements.append(Arrangement(pos, quat))
        direct = [_expand(m, keep) for m in s.direct]
        cascade = [_expand(m, keep) for m in s.cascade]
        return Plan(s.path, res.roadmap.configs, arrangements, direct, cascade, s.cost)

    def _planner_without(self, absent: int, keep: list[int]) -> Planner:
        if absent not in self._reduced:
            p = self.planner
            scene = replace(p.scene, objects=[p.scene.objects[i] for i in keep])
            self._reduced[absent] = Planner(scene, np.asarray(p.risks)[keep], p.options, roadmap=p.roadmap)
        return self._reduced[absent]

    @property
    def reduced_planners(self) -> dict[int, Planner]:
        """The planners built for sets of absent objects (bitmask -> planner of the scene without them)."""
        return dict(self._reduced)

    def close(self) -> None:
        """Stop the rollout threads of the planners built for absent objects (not the episode's own)."""
        for p in self._reduced.values():
            p.close()
        self._reduced.clear()

    def __enter__(self) -> PlannerReplanner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
