"""An optimality oracle on MuJoCo scenes, independent of the search's code.

The oracle enumerates every simple start-goal path of the search graph (built here from the
roadmap's edges or routes, not taken from the search), rolls each one out edge by edge through
``model.simulate`` from X0, drops paths with a failed transition and sums the pay-once risk of
the union of their direct and cascade sets by hand. Every search variant must return exactly
the least of those sums, on the paper's cascade example (hand-made roadmap) and on a shelf
instance (the union of its diversified routes; the full 15-route graph is the slow test).

Outcomes are memoized per (arrangement key, directed edge), the search's own cache key, and the
memo is shared with the search variants: the model is deterministic, so this only saves
rollouts, and every transition a variant asks for is one the oracle has already asked for (the
search explores simple-path prefixes, the oracle all of them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from casco_robot.scenarios import shelf_instance
from planning.heuristics import HEURISTICS
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.roadmap import RoadmapParams
from planning.search import casco_search
from planning.transition import Transition
from risk.levels import RiskWeights
from tests.planning.test_search_mujoco import ROUTE_B, cascade_scene

W = RiskWeights()


class MemoModel:
    """A transition model answering repeated (arrangement key, edge) queries from a memo."""

    def __init__(self, model):
        self.model = model
        self.memo: dict[tuple[bytes, tuple[int, int]], Transition] = {}
        self.calls = 0  # queries that reached the wrapped model

    @property
    def num_objects(self) -> int:
        return self.model.num_objects

    def simulate(self, arrangement, edge) -> Transition:
        key = (arrangement.key, (int(edge[0]), int(edge[1])))
        tr = self.memo.get(key)
        if tr is None:
            self.calls += 1
            tr = self.memo[key] = self.model.simulate(arrangement, edge)
        return tr

    def simulate_batch(self, queries) -> list[Transition]:
        return [self.simulate(x, e) for x, e in queries]

    def certain_direct(self, edge) -> int:
        return self.model.certain_direct(edge)


def adjacency(num_vertices: int, edges) -> list[list[int]]:
    adj: list[set[int]] = [set() for _ in range(num_vertices)]
    for u, v in edges:
        adj[int(u)].add(int(v))
        adj[int(v)].add(int(u))
    return [sorted(a) for a in adj]


def oracle(
    model, neighbors: Sequence[Sequence[int]], risks, start: int, goals, x0, paid: int = 0
) -> tuple[float, list[tuple[float, list[int]]]]:
    """(optimum, [(pay-once risk, path)] of every simple start-goal path whose rollouts all succeed).

    ``paid``: objects already paid for (a replan's Z0), never charged. Routes end at the first goal
    vertex they enter, as in the search."""
    goals = set(int(g) for g in goals)
    found: list[tuple[float, list[int]]] = []

    def walk(path: list[int], x, displaced: int) -> None:
        v = path[-1]
        if v in goals:
            risk = 0.0
            for i, r in enumerate(risks):  # by hand: each displaced object once, none of Z0
                if displaced >> i & 1 and not paid >> i & 1:
                    risk += float(r)
            found.append((risk, list(path)))
            return
        for w in neighbors[v]:
            if w in path:
                continue
            tr = model.simulate(x, (v, w))
            if tr.failure is not None:
                continue
            path.append(w)
            walk(path, tr.arrangement, displaced | tr.direct | tr.cascade)
            path.pop()

    walk([int(start)], x0, 0)
    return (min(r for r, _ in found) if found else float("inf")), found


VARIANTS = [dict(heuristic=h) for h in HEURISTICS] + [
    dict(heuristic="certain", batch_size=3),
    dict(heuristic="zero", length_optimal=True),
    dict(heuristic="combined", batch_size=2, length_optimal=True),
]


def assert_variants_reach(planner: Planner, model: MemoModel, neighbors, optimum: float, paths, paid: int = 0) -> None:
    rm = planner.roadmap
    x0 = planner.scene.arrangement()
    feasible = {tuple(p): r for r, p in paths}
    for v in VARIANTS:
        res = casco_search(
            neighbors,
            model,
            planner.risks,
            rm.start,
            [int(g) for g in rm.goals],
            x0,
            paid=paid,
            options=planner_search_options(**v),
        )
        assert res.status == "optimal", (v, res.status)
        assert res.cost == optimum, (v, res.cost, optimum)
        # the route returned is one of the oracle's, with the risk the oracle gave it
        assert feasible.get(tuple(res.path)) == res.cost, (v, res.path)


def test_cascade_example_oracle():
    scene, roadmap, risks = cascade_scene()
    with Planner(scene, risks, PlannerOptions(graph="roadmap", cache_dir=None), roadmap=roadmap) as pl:
        model = MemoModel(pl.model)
        neighbors = adjacency(roadmap.num_vertices, roadmap.edges())
        assert neighbors == [list(n) for n in pl.graph.neighbors]
        optimum, paths = oracle(model, neighbors, risks, roadmap.start, roadmap.goals, scene.arrangement())
        assert sorted(paths) == [(W[1], ROUTE_B), (W[1] + W[3], [0, 1, 2, 7])]
        assert optimum == W[1]  # the box alone: the route around it avoids the cascade into the glass
        calls = model.calls
        assert_variants_reach(pl, model, neighbors, optimum, paths)
        assert model.calls == calls  # every transition the search needed, the oracle had rolled out


@pytest.mark.parametrize("paid", [0b01, 0b10, 0b11])
def test_cascade_example_oracle_with_a_paid_set(paid):
    # A replan's Z0: paid objects are free, so with the box paid the route around it costs nothing,
    # and with the glass paid the shorter cascading route costs no more than the detour.
    scene, roadmap, risks = cascade_scene()
    with Planner(scene, risks, PlannerOptions(graph="roadmap", cache_dir=None), roadmap=roadmap) as pl:
        model = MemoModel(pl.model)
        neighbors = adjacency(roadmap.num_vertices, roadmap.edges())
        optimum, paths = oracle(model, neighbors, risks, roadmap.start, roadmap.goals, scene.arrangement(), paid=paid)
        charged = {
            0b01: {tuple(ROUTE_B): 0.0, (0, 1, 2, 7): W[3]},
            0b10: {tuple(ROUTE_B): W[1], (0, 1, 2, 7): W[1]},
            0b11: {tuple(ROUTE_B): 0.0, (0, 1, 2, 7): 0.0},
        }[paid]
        assert {tuple(p): r for r, p in paths} == charged
        assert optimum == min(charged.values())
        assert_variants_reach(pl, model, neighbors, optimum, paths, paid=paid)


def shelf_oracle(seed: int, n_routes: int, roadmap_dir):
    """Oracle and every variant on shelf_instance(seed), 200 nodes, the union of ``n_routes`` routes."""
    scene = shelf_instance(seed)
    risks = np.array([W[o.risk_level] for o in scene.objects])
    opts = PlannerOptions(roadmap=RoadmapParams(n_nodes=200, n_routes=n_routes), cache_dir=str(roadmap_dir))
    with Planner(scene, risks, opts) as pl:
        rm = pl.roadmap
        model = MemoModel(pl.model)
        neighbors = adjacency(rm.num_vertices, [e for r in rm.routes for e in zip(r[:-1], r[1:])])
        assert neighbors == [list(n) for n in pl.graph.neighbors]
        optimum, paths = oracle(model, neighbors, risks, rm.start, rm.goals, scene.arrangement())
        calls = model.calls
        assert_variants_reach(pl, model, neighbors, optimum, paths)
        assert model.calls == calls
        return optimum, paths


def test_shelf_oracle_smoke(tmp_path):
    # 8 routes of shelf instance 3: several feasible routes of different risk (instance 4's 8 routes, once
    # the smoke case, now all cost the same: its cheapest pushed the target, which fails: target_displaced).
    optimum, paths = shelf_oracle(3, 8, tmp_path)
    assert len({r for r, _ in paths}) >= 2, f"the risk must decide between the routes: {paths}"


@pytest.mark.slow
def test_shelf_oracle_15_routes(tmp_path):
    # The instance of test_search_mujoco's shelf tests: its stated optimum, now from the oracle.
    optimum, paths = shelf_oracle(7, 15, tmp_path)
    assert optimum == 2 * W[1], (optimum, sorted(paths))
    optimum, paths = shelf_oracle(4, 15, tmp_path)
    assert len({r for r, _ in paths}) >= 3, paths
