"""The paper's baselines on the same roadmap, start arrangement and risks as CaSCo.

- Collision-Free: movable objects are hard obstacles (edges whose sweep touches an object at
  X0 are removed); shortest path by joint-space length.
- Shortest Soft: contact allowed, shortest path by length, objects ignored.
- Uniform-MCR: unit object costs, static labels from X0 (exact MCR, ties by length).
- Weighted Static MCR: the semantic weights on the same static labels.
  Both follow the rule every method plans under (docs/design.md, "Rollout of an edge"): a plan may
  not push the goal's target or a never-disturb object, so an edge whose static label holds one is
  not used (the search methods' rollouts fail such a transition; the replay does for everyone).
- Direct-Only Dynamic: the CaSCo search with simulated scene evolution charging only A_e.
- CaSCo-Dijkstra (h = 0; the planner's default, ``planning.planner.FAST_HEURISTIC``), CaSCo-h_MCR,
  and CaSCo-certain (the certain-displacement bound, with the base options' batch size).

Every search method solves the same problem as the planner's options say (by default the
risk-optimal simple start-goal path, 300 s budget), only heuristic and cost mode differ.

Static labels are geometric: the objects whose collision shapes, at X0, the robot's collision
geometry touches (signed distance below ``label_margin``) somewhere along the commanded sweep.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from casco_robot.scene import Arrangement, Scene
from planning.planner import Planner
from planning.rollout import goal_target
from planning.search import SearchOptions, SearchResult
from planning.static_mcr import shortest_path, solve_mcr

METHODS = (
    "collision_free",
    "shortest_soft",
    "uniform_mcr",
    "weighted_static_mcr",
    "direct_only_dynamic",
    "casco_dijkstra",
    "casco_hmcr",
    "casco_certain",
)
SEARCH_METHODS = METHODS[4:]  # the CaSCo search with simulated scene evolution, in its four variants


@dataclass
class MethodResult:
    """What a method returns: a vertex path (empty if none), its status and effort."""

    method: str
    status: str  # "optimal" | "budget" | "no path" | "found" (non-optimizing baselines)
    path: list[int]
    planned_cost: float  # the cost the method itself optimized (its own model of the world)
    planning_time_s: float
    states: int
    rollouts: int
    shortcuts: int
    search: SearchResult | None = None


def untouchable(scene: Scene) -> int:
    """Bitmask of the objects no plan may displace: the goal's target and the never-disturb objects."""
    mask = 0
    for i, o in enumerate(scene.objects):
        if o.never_disturb:
            mask |= 1 << i
    t = goal_target(scene)
    return mask | (1 << t if t >= 0 else 0)


class StaticLabels:
    """Geometric edge labels at X0 (cached per directed edge; symmetric)."""

    def __init__(self, planner: Planner, arrangement: Arrangement | None = None, label_margin: float = 0.0) -> None:
        self.model = planner.model
        self.x0 = arrangement if arrangement is not None else planner.scene.arrangement()
        self.margin = float(label_margin)
        self._cache: dict[tuple[int, int], int] = {}
        self.time_s = 0.0

    def __call__(self, u: int, v: int) -> int:
        key = (min(u, v), max(u, v))
        lab = self._cache.get(key)
        if lab is None:
            t = time.perf_counter()
            lab = self.model.objects_touched(self.x0, key, self.margin)
            self.time_s += time.perf_counter() - t
            self._cache[key] = lab
        return lab


def _search_method(planner: Planner, method: str, base: SearchOptions) -> MethodResult:
    opts = {
        "direct_only_dynamic": replace(base, heuristic="mcr", cost_mode="direct_only", batch_size=1),
        "casco_dijkstra": replace(base, heuristic="zero", cost_mode="full", batch_size=1),
        "casco_hmcr": replace(base, heuristic="mcr", cost_mode="full", batch_size=1),
        "casco_certain": replace(base, heuristic="certain", cost_mode="full"),
    }[method]
    t = time.perf_counter()
    res = planner.plan(opts).search
    s = res.stats
    return MethodResult(
        method,
        res.status,
        list(res.path),
        float(res.cost),
        time.perf_counter() - t,
        s.distinct_states,
        s.rollouts,
        s.shortcuts,
        res,
    )


def run_method(
    planner: Planner, method: str, search: SearchOptions | None = None, labels: StaticLabels | None = None
) -> MethodResult:
    """Plan with ``method`` on the planner's roadmap/graph, start arrangement and risks."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; methods are {list(METHODS)}")
    search = search or planner.options.search
    if method in SEARCH_METHODS:
        return _search_method(planner, method, search)
    t = time.perf_counter()
    g = planner.graph
    rm = planner.roadmap
    goals = [int(x) for x in rm.goals]
    length = rm.edge_length
    if method == "shortest_soft":
        path, cost = shortest_path(g.neighbors, rm.start, goals, length)
        return MethodResult(method, "found" if path else "no path", path or [], 0.0, time.perf_counter() - t, 0, 0, 0)
    labels = labels or StaticLabels(planner)
    if method == "collision_free":
        path, cost = shortest_path(g.neighbors, rm.start, goals, length, blocked=lambda u, v: labels(u, v) != 0)
        return MethodResult(method, "found" if path else "no path", path or [], 0.0, time.perf_counter() - t, 0, 0, 0)
    weights = np.ones(len(planner.risks)) if method == "uniform_mcr" else planner.risks
    forbidden = untouchable(planner.scene)
    res = solve_mcr(
        g.neighbors, labels, weights, rm.start, goals, length, blocked=lambda u, v: bool(labels(u, v) & forbidden)
    )
    return MethodResult(
        method,
        "optimal" if res.path else "no path",
        res.path or [],
        float(res.cost),
        time.perf_counter() - t,
        res.labels_expanded,
        0,
        0,
    )
