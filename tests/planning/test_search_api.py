"""CaSCo search: result contents, statistics, time budget, input errors, the paper's cascade example."""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.errors import CascoError, ConfigError
from casco_robot.objectsets import RiskTable
from planning.graph import RoadmapGraph, SearchInputError
from planning.search import SearchOptions, casco_search
from planning.synthetic import CascadeRule, ContactRule, DelayedModel, SyntheticModel, exhaustive_search, make_instance


def cascade_example():
    """Two routes 0-1-3 (short) and 0-2-3 (long) both push the low-risk object a (risk 1);
    on the short one a lands against the fragile object b (risk 10) and displaces it."""
    push_a = (1, None, None), (2, None, None)
    contacts = {(0, 1): [ContactRule(0, push_a[0])], (0, 2): [ContactRule(0, push_a[1])]}
    cascades = {(0, 1): [CascadeRule(1, frozenset({0}), 1)]}
    model = SyntheticModel(2, 3, contacts, cascades, blocks={})
    pts = np.array([[0, 0], [1, 0], [1, 1], [2, 0]], float)
    graph = RoadmapGraph.of(
        [[1, 2], [0, 3], [0, 3], [1, 2]], edge_length=lambda u, w: float(np.linalg.norm(pts[u] - pts[w]))
    )
    return dict(graph=graph, model=model, risks=np.array([1.0, 10.0]), start=0, goal=3, x0=model.encode([0, 0]))


@pytest.mark.parametrize("variant", ["zero", "mcr", "certain", "max", "combined"])
def test_casco_avoids_the_cascade_that_direct_only_does_not_see(variant):
    p = cascade_example()
    res = casco_search(**p, options=SearchOptions(heuristic=variant))
    assert res.path == [0, 2, 3] and res.cost == 1.0 and res.cascade == [0, 0]
    if variant in ("zero", "mcr"):
        base = casco_search(**p, options=SearchOptions(heuristic=variant, cost_mode="direct_only"))
        # Both routes charge only a under direct-only costs; the shorter one wins the tie and
        # its realized risk includes the cascade into b.
        assert base.path == [0, 1, 3] and base.cost == 1.0 and base.risk == 11.0
        assert base.cascade[0] == 0b10


def test_result_replays_and_statistics_add_up():
    inst = make_instance(17)
    calls = inst.model.calls
    seen = []
    res = casco_search(
        **inst.problem(),
        options=SearchOptions(heuristic="max", on_iteration=lambda s: seen.append((s.rollouts, s.upper_bound))),
    )
    st = res.stats
    assert res.status == "optimal" and res.found
    assert st.rollouts + st.shortcuts == inst.model.calls - calls == st.evaluations > 0
    assert st.distinct_states >= len(res.path) and st.expansions > 0 and st.cache_hits >= 0
    assert 0 <= st.simulation_time_s <= st.total_time_s and 0 <= st.heuristic_time_s <= st.search_time_s
    assert len(seen) >= st.simulation_batches and seen[-1][1] == res.cost
    # bound history: nondecreasing LB below UB, closing at the optimum
    lbs = [lb for _, lb, _ in st.bounds]
    assert lbs == sorted(lbs) and all(lb <= ub for _, lb, ub in st.bounds)
    assert st.bounds[-1][1:] == (res.cost, res.cost)
    # the predicted arrangements and sets are what the model says along the path
    x, paid = inst.x0, 0
    for k, e in enumerate(zip(res.path, res.path[1:])):
        tr = inst.model.simulate(x, e)
        assert tr.arrangement == res.arrangements[k] and (tr.direct, tr.cascade) == (res.direct[k], res.cascade[k])
        x, paid = tr.arrangement, paid | tr.displaced
    assert res.paid == paid and RiskTable(inst.risks)(paid) == res.cost
    assert res.length == pytest.approx(sum(inst.graph.length(u, w) for u, w in zip(res.path, res.path[1:])))


def test_time_budget_returns_best_so_far_and_never_hangs():
    inst = make_instance(14)  # Dijkstra needs ~100 evaluations and finds a route early
    optimum = exhaustive_search(**inst.problem()).optimum
    full = casco_search(**inst.problem(), options=SearchOptions(heuristic="zero"))
    assert full.stats.evaluations > 20
    statuses = set()
    for budget in range(1, full.stats.evaluations, 3):
        now = [0.0]

        def advance(dt):
            now[0] += dt  # noqa: B023

        slow = DelayedModel(inst.model, 1.0, advance=advance)  # every transition costs 1 s of fake time
        res = casco_search(
            inst.graph,
            slow,
            inst.risks,
            inst.start,
            inst.goal,
            inst.x0,
            options=SearchOptions(heuristic="zero", time_budget_s=budget - 0.5, clock=lambda: now[0]),  # noqa: B023
        )
        assert res.status in ("budget", "optimal")
        assert res.stats.evaluations <= budget  # stops at the first check after the deadline
        if res.status == "budget":
            assert res.stats.lower_bound <= optimum
            if res.found:
                assert res.cost >= optimum and res.path[-1] == inst.goal
        else:
            assert res.cost == optimum
        statuses.add((res.status, res.found))
    assert ("budget", True) in statuses and ("budget", False) in statuses


def test_start_at_goal_and_unreachable_goal():
    inst = make_instance(3)
    res = casco_search(**inst.problem() | {"goal": inst.start})
    assert res.status == "optimal" and res.path == [inst.start] and res.cost == 0 and res.stats.evaluations == 0
    adj = [list(ws) for ws in inst.graph.neighbors] + [[]]  # an isolated extra vertex
    res = casco_search(adj, inst.model, inst.risks, inst.start, len(adj) - 1, inst.x0)
    assert res.status == "no path" and not res.found and res.cost == np.inf and res.stats.evaluations == 0


def test_lambda_length_trades_risk_for_length():
    for seed in range(20):
        inst = make_instance(seed)
        base = casco_search(**inst.problem())
        if not base.found:
            continue
        heavy = casco_search(**inst.problem(), options=SearchOptions(lambda_length=100.0))
        assert heavy.cost + 100.0 * heavy.length <= base.cost + 100.0 * base.length + 1e-9
        assert heavy.cost >= base.cost and heavy.length <= base.length + 1e-9


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"risks": np.ones(2)}, "risks has shape"),
        ({"risks": -np.ones(4)}, "risks must be finite and >= 0"),
        ({"start": 99}, "start 99"),
        ({"goal": [0, 42]}, "goal vertex 42"),
        ({"goal": []}, "goal is an empty set"),
        ({"x0": "nope"}, "x0 must be an Arrangement"),
        ({"graph": [[1], [5]]}, "neighbors[1] contains 5"),
        ({"graph": [[0]]}, "self-loop"),
        ({"model": object()}, "TransitionModel"),
    ],
)
def test_bad_inputs_are_named(change, needle):
    inst = make_instance(0, objects=(4, 4))
    p = inst.problem() | change
    with pytest.raises(SearchInputError) as err:
        casco_search(**p)
    assert needle in str(err.value) and isinstance(err.value, CascoError)


def test_bad_x0_size_and_paid_mask_are_named():
    inst = make_instance(0, objects=(4, 4))
    with pytest.raises(SearchInputError, match="x0 has 3 objects"):
        casco_search(**inst.problem() | {"x0": SyntheticModel(3, 3, {}, {}, {}).encode([0, 0, 0])})
    with pytest.raises(SearchInputError, match="paid"):
        casco_search(**inst.problem(), paid=1 << 4)


@pytest.mark.parametrize(
    "options,needle",
    [
        (dict(heuristic="astar"), "heuristic 'astar' is not one of"),
        (dict(cost_mode="half"), "cost_mode 'half'"),
        (dict(heuristic="certain", cost_mode="direct_only"), "not admissible with cost_mode 'direct_only'"),
        (dict(batch_size=0), "batch_size"),
        (dict(time_budget_s=0), "time_budget_s"),
        (dict(lambda_length=-1), "lambda_length"),
        (dict(frontier_cap=0), "frontier_cap"),
    ],
)
def test_bad_options_are_named(options, needle):
    inst = make_instance(0)
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(")):
        casco_search(**inst.problem(), options=SearchOptions(**options))
