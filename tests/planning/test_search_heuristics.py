"""Unit checks of the heuristics' frontiers on hand-made graphs."""

from __future__ import annotations

import numpy as np

from casco_robot.objectsets import RiskTable
from planning.heuristics import CertainHeuristic, HMCRHeuristic
from planning.search import Outcome, TransitionCache

# diamond: 0 -> 1 -> 3 and 0 -> 2 -> 3, goal 3
DIAMOND = ((1, 2), (3,), (3,), ())
RISK = RiskTable(np.array([1.0, 2.0, 4.0]))


def test_certain_frontier_keeps_subset_minimal_label_unions():
    labels = {(0, 1): 0b001, (1, 3): 0b100, (0, 2): 0b010, (2, 3): 0b110}
    h = CertainHeuristic(DIAMOND, {3}, labels, RISK, cap=8)
    assert sorted(h.frontier[0]) == [0b101, 0b110]
    assert h.state_bound(0, 0, 0) == 5.0  # min(1 + 4, 2 + 4)
    assert h.state_bound(0, 0, 0b100) == 5.0  # paid 4 still counts in the final risk: min(5, 6)
    assert h.edge_bound(0, 2, 0) == 6.0
    capped = CertainHeuristic(DIAMOND, {3}, labels, RISK, cap=1)
    assert capped.frontier[0] == [0b100] and capped.merges >= 1  # intersection of the two sets


def test_mcr_frontier_follows_cached_evolution_and_grows_with_the_cache():
    relevant = DIAMOND
    cache = TransitionCache(relevant)
    h = HMCRHeuristic(cache, relevant, {3}, RISK)
    cache.listeners.append(h.on_cached)
    assert h.frontier(0, 0) == [0]  # nothing cached: zero beyond the first unsimulated edge
    cache.put(0, 0, 1, Outcome(1, 0b001, 0b010, None, True))  # pushes a directly, b by cascade
    assert h.frontier(0, 0) == [0]  # (0, X0) still has the unsimulated edge (0, 2)
    cache.put(0, 0, 2, Outcome(-1, 0, 0, "blocked", True))  # the other route fails
    assert h.frontier(0, 0) == [0b001]  # only A_e is charged, not the cascade
    assert h.state_bound(0, 0, 0) == 1.0
    cache.put(1, 1, 3, Outcome(2, 0b100, 0, None, True))
    assert h.frontier(0, 0) == [0b101] and h.state_bound(0, 0, 0b100) == 5.0
    full = HMCRHeuristic(cache, relevant, {3}, RISK, charge="displaced")
    assert full.frontier(0, 0) == [0b111]
