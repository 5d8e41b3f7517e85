"""The per-edge lazy certain bound (graphs above certain_edge_limit) against brute force on synthetic worlds."""

from __future__ import annotations

import functools

import numpy as np

from planning.heuristics import EdgeCertainHeuristic
from planning.search import SearchOptions, casco_search
from planning.synthetic import simple_path_reference
from tests.planning.test_search_synthetic import _state_key, suite

# certain_edge_limit=0: every graph is "too large" for the backward fixpoint, so "certain" bounds each pending
# edge by its own label, computed when the entry is first popped.
LAZY = dict(heuristic="certain", certain_edge_limit=0, record_trace=True)


@functools.cache
def lazy_runs():
    return [
        (
            inst,
            ref,
            casco_search(**inst.problem(), options=SearchOptions(**LAZY)),
            casco_search(**inst.problem(), options=SearchOptions(**LAZY, simple_paths=True, length_optimal=False)),
        )
        for inst, ref, _ in suite()[::2]
    ]


def test_walks_return_the_brute_force_optimum_with_fewer_evaluations_than_dijkstra():
    saved = 0
    for inst, ref, res, _ in lazy_runs():
        assert res.stats.certain_skipped and res.stats.certain_labels == 0
        assert res.cost == ref.optimum, (inst.seed, res.cost, ref.optimum)
        assert res.status == ("no path" if ref.optimum == np.inf else "optimal")
        dijkstra = casco_search(**inst.problem(), options=SearchOptions(heuristic="zero"))
        assert res.stats.evaluations <= dijkstra.stats.evaluations
        saved += dijkstra.stats.evaluations - res.stats.evaluations
    assert saved > 0  # some edges are never simulated because their label already costs too much


def test_simple_paths_risk_only_return_the_enumerated_optimum():
    labelled = 0
    for inst, _, _, res in lazy_runs():
        risk, _ = simple_path_reference(**inst.problem())
        assert res.cost == risk, (inst.seed, res.cost, risk)
        labelled += res.stats.edge_labels
    assert labelled > 1000


def test_bounds_are_admissible_and_consistent():
    checked = raised = 0
    for inst, ref, res, _ in lazy_runs():
        tr = res.trace
        for s, values in tr.bounds.items():
            assert max(values) <= ref.total_to_go[_state_key(res, s)], (inst.seed, s)
        for _s, _e, _s2, f, f2 in tr.transitions:
            assert f <= f2
            checked += 1
        for s, e, f, fp in tr.pending:
            assert f <= fp, (inst.seed, s, e, f, fp)
            raised += fp > f
        for s, e, fp, s2, f2 in tr.resolved:
            assert fp <= f2, (inst.seed, s, e, fp, s2, f2)
    assert checked > 1000 and raised > 100  # labels do raise pending bounds


def test_the_heuristic_labels_each_edge_once():
    calls = []

    def label(e):
        calls.append(e)
        return 0b10

    h = EdgeCertainHeuristic(label, lambda z: float(z.bit_count()))
    assert h.quick_pending_bound(0, 0, 0b1, (0, 1)) == 1.0
    assert h.pending_bound(0, 0, 0b1, (0, 1)) == 2.0 and h.pending_bound(3, 5, 0, (0, 1)) == 1.0
    assert calls == [(0, 1)]
