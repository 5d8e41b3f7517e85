"""A search seeded with an incumbent route: still the optimum of the whole graph, never worse than the seed."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from planning.graph import SearchInputError
from planning.search import SearchOptions, casco_search
from planning.synthetic import make_instance, simple_path_reference


def _random_simple_route(inst, rng: np.random.Generator) -> list[int] | None:
    """A random simple start-goal path (randomized DFS), or None if the goal is unreachable."""
    goals = {inst.goal} if isinstance(inst.goal, (int, np.integer)) else set(inst.goal)
    path, seen = [inst.start], {inst.start}

    def dfs(v):
        if v in goals:
            return True
        for w in rng.permutation(inst.graph.neighbors[v]).tolist():
            if w not in seen:
                seen.add(w)
                path.append(w)
                if dfs(w):
                    return True
                path.pop()
        return False

    return list(path) if dfs(inst.start) else None


def _route_cost(inst, path):
    """Pay-once risk of ``path`` under the instance's model, None if a transition fails."""
    x, z = inst.x0, 0
    for u, w in zip(path[:-1], path[1:]):
        tr = inst.model.simulate(x, (u, w))
        if tr.failure is not None:
            return None
        x, z = tr.arrangement, z | tr.direct | tr.cascade
    return float(sum(inst.risks[i] for i in range(len(inst.risks)) if z >> i & 1))


@functools.cache
def _cases():
    rng = np.random.default_rng(0)
    out = []
    for seed in range(0, 240, 3):
        inst = make_instance(seed)
        route = _random_simple_route(inst, rng)
        if route is not None:
            out.append((inst, route, simple_path_reference(**inst.problem())))
    return out


@pytest.mark.parametrize("variant", ("zero", "certain", "combined"))
@pytest.mark.parametrize("length_optimal", (True, False))
def test_seeded_search_returns_the_whole_graph_optimum(variant, length_optimal):
    seeded = failed = 0
    for inst, route, (risk, length) in _cases():
        opts = SearchOptions(heuristic=variant, simple_paths=True, length_optimal=length_optimal)
        res = casco_search(**inst.problem(), options=opts, incumbent=route)
        assert res.cost == risk, (inst.seed, route, res.cost, risk)
        assert res.status == ("no path" if risk == np.inf else "optimal")
        if length_optimal:
            assert res.length == pytest.approx(length, rel=1e-12, abs=1e-12)
        seed_cost = _route_cost(inst, route)
        assert res.stats.seeded == (seed_cost is not None)
        seeded += res.stats.seeded
        failed += seed_cost is None
        if seed_cost is not None:
            assert res.stats.first_route_s is not None and res.stats.upper_bound <= seed_cost
    assert seeded > 20 and failed > 0  # both kinds of incumbent occur


def test_a_budget_stop_returns_the_incumbent():
    # The deadline has passed at the first check: what comes back is the evaluated incumbent.
    checked = 0
    for inst, route, (risk, _) in _cases():
        seed_cost = _route_cost(inst, route)
        if seed_cost is None:
            continue
        calls = []

        def clock():
            calls.append(None)  # noqa: B023
            return 0.0 if len(calls) == 1 else 10.0  # noqa: B023  (search start, then past the deadline)

        opts = SearchOptions(heuristic="zero", simple_paths=True, length_optimal=False, time_budget_s=0.5, clock=clock)
        res = casco_search(**inst.problem(), options=opts, incumbent=route)
        # a zero-risk incumbent is optimal at once: nothing can have a key below UB
        assert res.status == ("optimal" if seed_cost == 0 else "budget")
        assert res.path == route and res.cost == seed_cost >= risk
        assert res.stats.expansions == 0 and res.stats.seeded
        checked += 1
    assert checked > 20


def test_bad_incumbents_are_named():
    inst, route, _ = _cases()[0]
    for bad, what in (([inst.goal], "does not lead"), (route + route[-1:], "revisits"), (["a"], "sequence")):
        with pytest.raises(SearchInputError, match=what):
            casco_search(**inst.problem(), options=SearchOptions(simple_paths=True), incumbent=bad)


def test_failed_transitions_are_counted_by_kind_and_named_in_the_no_plan_error():
    from casco_app.pipeline import no_plan_message

    inst = make_instance(3)
    s0 = inst.model.decode(inst.x0)
    out_of_start = [(inst.start, int(w)) for w in inst.graph.neighbors[inst.start]]
    for e in out_of_start:  # every way out of the start is blocked while object 0 stays put
        inst.model.blocks[e] = [(0, int(s0[0]))]
    inst.model._memo.clear()
    res = casco_search(**inst.problem(), options=SearchOptions(simple_paths=True))
    assert res.status == "no path"
    # every evaluated way out failed (a way into a dead end is pruned, never evaluated)
    n = res.stats.failures
    assert 1 <= n <= len(out_of_start) and res.stats.failure_kinds == {"blocked": n}

    class Plan:
        search = res

    msg = no_plan_message(Plan, 60.0)
    assert f"failed transitions: blocked {n}" in msg and "--force-limit 60 N" in msg
    assert "force-limit" not in no_plan_message(Plan, None)
