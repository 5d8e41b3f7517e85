"""CaSCo search vs brute force on seeded synthetic worlds: optimality, evaluations, admissibility, consistency."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest

from casco_robot.objectsets import RiskTable
from planning.search import SearchOptions, casco_search
from planning.synthetic import exhaustive_search, make_instance, simple_path_optimum, simple_path_reference

DYNAMIC_SEEDS = range(240)
STATIC_SEEDS = range(1000, 1060)
VARIANTS = ("zero", "mcr", "certain", "max", "combined")


@functools.cache
def suite():
    """300 instances, each with its exhaustive reference and one traced search per variant."""
    out = []
    for seed, static in itertools.chain(((s, False) for s in DYNAMIC_SEEDS), ((s, True) for s in STATIC_SEEDS)):
        inst = make_instance(seed, static=static)
        ref = exhaustive_search(**inst.problem())
        runs = {
            h: casco_search(**inst.problem(), options=SearchOptions(heuristic=h, record_trace=True)) for h in VARIANTS
        }
        out.append((inst, ref, runs))
    return out


def test_suite_is_large_and_varied():
    items = suite()
    assert len(items) >= 300
    optima = [ref.optimum for _, ref, _ in items]
    assert sum(0 < o < np.inf for o in optima) >= 150  # mostly instances with a nontrivial cost
    assert any(o == np.inf for o in optima) and any(o == 0 for o in optima)


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_returns_the_brute_force_optimum(variant):
    for inst, ref, runs in suite():
        res = runs[variant]
        assert res.cost == ref.optimum, (inst.seed, inst.static, variant, res.cost, ref.optimum)
        assert res.status == ("no path" if ref.optimum == np.inf else "optimal")


def test_returned_routes_replay_to_their_reported_cost():
    for inst, _ref, runs in suite():
        for _variant, res in runs.items():
            if not res.found:
                continue
            assert res.path[0] == inst.start and res.path[-1] == inst.goal
            x, paid = inst.x0, 0
            for k, e in enumerate(zip(res.path, res.path[1:])):
                assert e[1] in inst.graph.neighbors[e[0]]
                tr = inst.model.simulate(x, e)
                assert tr.ok and tr.arrangement == res.arrangements[k]
                assert (tr.direct, tr.cascade) == (res.direct[k], res.cascade[k])
                x, paid = tr.arrangement, paid | tr.displaced
            assert RiskTable(inst.risks)(paid) == res.cost == res.risk


def test_simple_path_enumeration_agrees_where_revisiting_cannot_help():
    revisit_helps = 0
    for inst, ref, _ in suite():
        simple = simple_path_optimum(**inst.problem())
        assert simple >= ref.optimum  # simple paths are a subset of the walks
        if inst.static:
            assert simple == ref.optimum, inst.seed  # loop erasure never costs more in a static world
        elif simple > ref.optimum:
            revisit_helps += 1
    # The dynamic world does contain instances where only a non-simple route is optimal
    # (push a blocker away, come back), which is why the exhaustive search is the reference.
    assert revisit_helps >= 1


def test_ties_are_broken_identically_by_every_variant():
    # With lambda = 0 the result is lexicographically optimal in (risk, length), so all variants
    # agree on the length too, not only on the risk.
    for inst, ref, runs in suite():
        if ref.optimum == np.inf:
            continue
        lengths = {h: r.length for h, r in runs.items()}
        assert max(lengths.values()) - min(lengths.values()) <= 1e-9 * (1 + min(lengths.values())), (inst.seed, lengths)


def test_no_variant_evaluates_more_transitions_than_dijkstra_in_total():
    totals = {h: sum(runs[h].stats.evaluations for _, _, runs in suite()) for h in VARIANTS}
    for h in VARIANTS:
        assert totals[h] <= totals["zero"], totals
    assert totals["certain"] < totals["zero"]  # the certain bound actually prunes


def test_cache_reading_heuristics_do_prune():
    # h_MCR is positive wherever its frontier is closed; count states where it exceeded g.
    for variant in ("mcr", "combined"):
        positive = 0
        for inst, _, runs in suite():
            risk = RiskTable(inst.risks)
            positive += sum(max(v) > risk(s[2]) for s, v in runs[variant].trace.bounds.items())
        assert positive > 0, variant


def _state_key(res, s):
    v, x, z = s[:3]
    return (v, res.trace.arrangements[x].key, z)


@pytest.mark.parametrize("variant", VARIANTS)
def test_heuristic_never_exceeds_brute_force_cost_to_go(variant):
    checked = 0
    for inst, ref, runs in suite():
        res = runs[variant]
        for s, values in res.trace.bounds.items():
            truth = ref.total_to_go[_state_key(res, s)]
            for f in values:
                assert f <= truth, (inst.seed, variant, s, f, truth)
                checked += 1
    assert checked > 1000


@pytest.mark.parametrize("variant", VARIANTS)
def test_heuristic_is_consistent_on_every_evaluated_transition(variant):
    checked = 0
    for inst, _ref, runs in suite():
        tr = runs[variant].trace
        assert runs[variant].stats.frontier_truncations == 0  # exact frontiers: consistency is guaranteed
        for s, e, s2, f, f2 in tr.transitions:
            # h(s) <= c(s, s') + h(s')  <=>  F(s) <= F(s') (bounds on the final paid risk)
            assert f <= f2, (inst.seed, variant, s, e, s2, f, f2)
            checked += 1
        # A pending entry's bound sits between its state's bound and its successor's.
        for s, e, f, fp in tr.pending:
            assert f <= fp, (inst.seed, variant, s, e, f, fp)
        for s, e, fp, s2, f2 in tr.resolved:
            assert fp <= f2, (inst.seed, variant, s, e, fp, s2, f2)
    assert checked > 1000


@pytest.mark.parametrize("variant,batch", [("zero", 4), ("mcr", 3), ("combined", 8), ("max", 2)])
def test_batched_evaluation_gives_the_same_optimum(variant, batch):
    more = 0
    for inst, ref, runs in suite()[::2]:
        res = casco_search(**inst.problem(), options=SearchOptions(heuristic=variant, batch_size=batch))
        assert res.cost == ref.optimum, (inst.seed, variant, batch)
        assert res.stats.simulation_batches <= runs[variant].stats.simulation_batches
        more += res.stats.evaluations > runs[variant].stats.evaluations
    assert more > 0  # batches did simulate speculatively


@functools.cache
def direct_only_reference(index):
    inst = suite()[index][0]
    return exhaustive_search(**inst.problem(), cost_mode="direct_only")


@pytest.mark.parametrize("variant", ["zero", "mcr"])
def test_direct_only_cost_mode_matches_its_brute_force(variant):
    for index in range(0, len(suite()), 6):
        inst = suite()[index][0]
        ref = direct_only_reference(index)
        res = casco_search(**inst.problem(), options=SearchOptions(heuristic=variant, cost_mode="direct_only"))
        assert res.cost == ref.optimum, (inst.seed, variant)
        if res.found:
            assert res.risk >= res.cost  # the route's full pay-once risk includes its cascades


@functools.cache
def paid_and_goal_set_case(index):
    inst = suite()[index][0]
    rng = np.random.default_rng(index)
    paid = int(rng.integers(0, 1 << inst.model.num_objects))
    goals = frozenset({inst.goal, int(rng.integers(inst.graph.num_vertices))})
    problem = inst.problem() | {"goal": goals}
    return inst, problem, paid, exhaustive_search(**problem, paid=paid)


@pytest.mark.parametrize("variant", VARIANTS)
def test_initial_paid_set_and_goal_sets(variant):
    for index in range(0, len(suite()), 7):
        inst, problem, paid, ref = paid_and_goal_set_case(index)
        res = casco_search(**problem, paid=paid, options=SearchOptions(heuristic=variant, record_trace=True))
        assert res.cost == ref.optimum, (inst.seed, variant, paid, problem["goal"])
        if res.found:
            assert res.path[-1] in problem["goal"] and res.paid & paid == paid
        for s, values in res.trace.bounds.items():
            assert max(values) <= ref.total_to_go[_state_key(res, s)]


def test_a_tiny_certain_frontier_cap_stays_optimal_and_consistent():
    merged = 0
    for inst, ref, _runs in suite()[::4]:
        res = casco_search(
            **inst.problem(), options=SearchOptions(heuristic="certain", frontier_cap=1, record_trace=True)
        )
        assert res.cost == ref.optimum
        merged += res.stats.frontier_merges > 0
        assert all(f <= f2 for *_, f, f2 in res.trace.transitions)
        assert all(f <= fp for *_, f, fp in res.trace.pending)
    assert merged > 0  # the cap was actually exercised


def test_certain_labels_are_sound():
    # Every certain label of an edge, for every arrangement in which the object is still at its
    # start pose, is displaced by any successful transition (random arrangements per edge).
    rng = np.random.default_rng(3)
    checked = 0
    for inst, _, _ in suite()[::3]:
        model, m, K = inst.model, inst.model.num_objects, inst.model.num_states
        for e in inst.graph.edges():
            label = model.certain_direct(e)
            if not label:
                continue
            for _ in range(12):
                states = rng.integers(0, K, size=m)
                states[[i for i in range(m) if label >> i & 1]] = 0
                x = model.encode(states.tolist())
                tr = model.simulate(x, e)
                if tr.ok:
                    at_start = sum(1 << i for i, q in enumerate(states) if q == 0)
                    assert label & at_start & ~tr.displaced == 0, (inst.seed, e, states)
                    checked += 1
    assert checked > 1000


# -- simple paths: the problem (no roadmap vertex revisited), against simple-path enumeration --


@functools.cache
def simple_suite():
    """The same 300 instances with simple_paths=True: lexicographic reference and one traced search per variant."""
    out = []
    for inst, _, _ in suite():
        ref = simple_path_reference(**inst.problem())
        runs = {
            h: casco_search(**inst.problem(), options=SearchOptions(heuristic=h, simple_paths=True, record_trace=True))
            for h in VARIANTS
        }
        out.append((inst, ref, runs))
    return out


def _is_simple(path):
    return len(set(path)) == len(path)


@pytest.mark.parametrize("variant", VARIANTS)
def test_simple_paths_every_variant_returns_the_enumerated_optimum(variant):
    for inst, (risk, length), runs in simple_suite():
        res = runs[variant]
        assert res.cost == risk, (inst.seed, inst.static, variant, res.cost, risk)
        assert res.status == ("no path" if risk == np.inf else "optimal")
        if res.found:
            assert _is_simple(res.path), res.path
            assert res.length == pytest.approx(length, rel=1e-12, abs=1e-12)  # lexicographic (risk, length)


def test_simple_paths_differ_from_walks_where_revisiting_helps():
    # The walk optimum is a lower bound; somewhere only a revisiting walk reaches it (so the two modes
    # are different problems and both are needed).
    differs = 0
    for (_inst, walk_ref, _), (_, (risk, _), _) in zip(suite(), simple_suite()):
        assert risk >= walk_ref.optimum
        differs += risk > walk_ref.optimum
    assert differs >= 1


@pytest.mark.parametrize("variant", VARIANTS)
def test_simple_paths_risk_only_stopping_keeps_the_risk_and_saves_work(variant):
    saved = 0
    for inst, (risk, length), runs in simple_suite()[::2]:
        res = casco_search(
            **inst.problem(), options=SearchOptions(heuristic=variant, simple_paths=True, length_optimal=False)
        )
        assert res.cost == risk, (inst.seed, variant)
        if res.found:
            assert _is_simple(res.path) and res.length >= length - 1e-12
        saved += runs[variant].stats.evaluations - res.stats.evaluations
        assert res.stats.evaluations <= runs[variant].stats.evaluations
    assert saved > 0


@pytest.mark.parametrize("variant", VARIANTS)
def test_simple_paths_heuristic_is_admissible_and_consistent(variant):
    # F(s) <= the brute-force simple-path cost-to-go of (v, X, Z, C) at every traced state, and
    # F(s) <= F(s') on every evaluated transition.
    checked = 0
    for inst, _, runs in simple_suite()[::5]:
        res, p = runs[variant], inst.problem()
        for s, values in res.trace.bounds.items():
            v, x, z, c = s
            truth = simple_path_reference(**(p | {"start": v, "x0": res.trace.arrangements[x]}), z=z, allowed=c)[0]
            assert max(values) <= truth, (inst.seed, variant, s, values, truth)
            checked += 1
        for s, _e, s2, f, f2 in res.trace.transitions:
            assert f <= f2 and s2[0] not in (s[0],) and s2[3] & ~s[3] == 0  # C only shrinks
    assert checked > 300


def test_simple_paths_with_initial_paid_set_and_goal_sets():
    for index in range(0, len(suite()), 7):
        inst, problem, paid, _ = paid_and_goal_set_case(index)
        risk, _ = simple_path_reference(**problem, paid=paid)
        for variant in ("zero", "certain", "combined"):
            res = casco_search(**problem, paid=paid, options=SearchOptions(heuristic=variant, simple_paths=True))
            assert res.cost == risk, (inst.seed, variant)
            if res.found:
                assert res.path[-1] in problem["goal"] and _is_simple(res.path)


def test_simple_paths_batched_evaluation_gives_the_same_optimum():
    for inst, (risk, _), _ in simple_suite()[1::3]:
        res = casco_search(
            **inst.problem(),
            options=SearchOptions(heuristic="certain", simple_paths=True, batch_size=3, length_optimal=False),
        )
        assert res.cost == risk


@functools.cache
def target_suite():
    """Instances whose object 0 is the goal's target, with the brute-force optimum with and without the rule."""
    out = []
    for seed in range(60):
        inst = make_instance(seed)
        inst.model.target = 0b1
        out.append(
            (
                inst,
                exhaustive_search(**inst.problem()).optimum,
                exhaustive_search(**make_instance(seed).problem()).optimum,
            )
        )
    return out


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_goal_target_that_must_not_move_keeps_every_variant_exact(variant):
    # Object 0 is the goal's target: a transition that moves it fails ("target_displaced"). A failure only
    # removes successors, so every bound stays admissible: each variant still returns the brute-force optimum,
    # no returned route moves the target, and somewhere the rule changes the optimum.
    changed = refused = 0
    for inst, optimum, free_optimum in target_suite():
        res = casco_search(**inst.problem(), options=SearchOptions(heuristic=variant))
        assert res.cost == optimum, (inst.seed, variant, res.cost, optimum)
        assert optimum >= free_optimum
        changed += optimum != free_optimum
        refused += res.stats.failure_kinds.get("target_displaced", 0) > 0
        if res.found:
            assert all(not ((a | b) & 1) for a, b in zip(res.direct, res.cascade))
    assert changed >= 1 and refused >= 10
