"""Options, counters and result of a CaSCo search (planning/search.py, ``casco_search``).

``SearchOptions`` chooses the heuristic, the budget, the batch size, the problem (simple paths or
walks, risk-only or lexicographic stopping, cost mode) and checks its own ranges; ``SearchStats``
are the counters and timings of one search, ``SearchResult`` its route with the predicted
arrangements and sets, ``SearchTrace`` what the exactness tests check. All are importable from
:mod:`planning.search` too.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from casco_robot.errors import ConfigError
from casco_robot.scene import Arrangement
from planning.heuristics import HEURISTICS, INF
from planning.openlist import State
from planning.transition import Edge

STATUSES = ("optimal", "budget", "no path")
COST_MODES = ("full", "direct_only")


@dataclass
class SearchOptions:
    """Options of :func:`casco_search`.

    Fields:
        heuristic: "zero" (CaSCo-Dijkstra), "mcr" (the paper's h_MCR), "certain" (certain-
            displacement bound, no simulation), "max" (max of mcr and certain), "combined"
            (this project's bound: cached evolution charging A|B, certain suffix). The project's
            fastest optimal variant on MuJoCo scenes is ``planning.planner.FAST_HEURISTIC``; the
            planner's defaults are ``planning.planner.planner_search_options()``. These
            dataclass defaults (walks, lexicographic stopping, no budget) are the reference
            problem of the synthetic exactness tests.
        time_budget_s: wall-clock budget (None: unlimited). When exhausted the best route found
            so far is returned with status "budget". A simulation already started finishes.
        batch_size: pending transitions simulated per ``model.simulate_batch`` call; the
            extra ones are the next best pending entries (with a cache-free heuristic the
            search works ahead in key order, expanding states, to find them). The optimal
            cost does not change.
        lambda_length: weight of the secondary path-length term J + lambda * L (default 0:
            length only breaks ties between equal-risk routes).
        certain_edge_limit: the certain bound needs a label per edge of the searched graph before
            the first rollout (a sweep and an overlap test each; see
            docs/measurements.md#when-the-certain-bound-is-prepared); above this many
            goal-reachable directed edges it is not prepared (stats.certain_skipped) and
            "certain" bounds each pending edge by its own label instead, computed when the entry
            is first popped (EdgeCertainHeuristic, stats.edge_labels), so a whole-roadmap search
            starts at once; "max"/"combined" use empty labels there. None: no limit.
        frontier_cap: largest certain-label frontier per vertex; beyond it two sets are
            replaced by their intersection (still admissible and consistent, weaker).
        mcr_label_limit: most labels one h_MCR / combined frontier computation may create;
            beyond it the unfinished labels become frontier sets (admissible, possibly
            inconsistent: states are then re-expanded when reached more cheaply; counted in
            stats.frontier_truncations). None: no limit.
        simple_paths: routes may not revisit a roadmap vertex (the planner's optimality: the best
            *simple* start-goal path). The state then carries C, the set of vertices reachable
            from its vertex without revisiting (see "Simple paths" in the module docstring);
            the search stays exact for that problem and the augmented space is finite.
            False: walks may revisit vertices (DESIGN.md; possibly infinite zero-cost plateaus).
        length_optimal: True returns the lexicographic optimum in (risk, length) (stops when
            the smallest key is >= (UB risk, UB length)); False returns a risk-optimal route
            and stops as soon as no open entry's risk bound is below UB (length then only
            orders the search: equal-risk alternatives are not explored to prove shortness).
        cost_mode: "full" charges A_e | B_e (CaSCo); "direct_only" charges only A_e (the
            Direct-Only Dynamic baseline; only "zero" and "mcr" are valid heuristics there,
            because certain labels hold only for objects never displaced, paid or not).
        on_iteration: called with the live SearchStats after every simulation batch and every
            upper-bound improvement (for logging, e.g. to Rerun).
        record_trace: keep every generated state and transition with its bounds (tests).
        clock: time source (seconds); tests inject a fake clock to check the budget.
    """

    heuristic: str = "mcr"
    time_budget_s: float | None = None
    batch_size: int = 1
    lambda_length: float = 0.0
    frontier_cap: int = 64
    certain_edge_limit: int | None = None
    mcr_label_limit: int | None = 2000
    cost_mode: str = "full"
    simple_paths: bool = False
    length_optimal: bool = True
    on_iteration: Callable[[SearchStats], None] | None = None
    record_trace: bool = False
    clock: Callable[[], float] = time.perf_counter

    def validate(self) -> None:
        """Raise ConfigError naming the first option outside its range or an inadmissible combination."""
        if self.heuristic not in HEURISTICS:
            raise ConfigError(f"heuristic {self.heuristic!r} is not one of {HEURISTICS}")
        if self.cost_mode not in COST_MODES:
            raise ConfigError(f"cost_mode {self.cost_mode!r} is not one of {COST_MODES}")
        if self.cost_mode == "direct_only" and self.heuristic not in ("zero", "mcr"):
            raise ConfigError(
                f"heuristic {self.heuristic!r} is not admissible with cost_mode 'direct_only' "
                "(certain labels may hit objects displaced by an earlier, uncharged cascade); use 'zero' or 'mcr'"
            )
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ConfigError(f"time_budget_s must be > 0 or None, got {self.time_budget_s}")
        if isinstance(self.batch_size, bool) or int(self.batch_size) != self.batch_size or self.batch_size < 1:
            raise ConfigError(f"batch_size must be an integer >= 1, got {self.batch_size}")
        if not (self.lambda_length >= 0 and np.isfinite(self.lambda_length)):
            raise ConfigError(f"lambda_length must be finite and >= 0, got {self.lambda_length}")
        if self.mcr_label_limit is not None and (
            isinstance(self.mcr_label_limit, bool)
            or int(self.mcr_label_limit) != self.mcr_label_limit
            or self.mcr_label_limit < 1
        ):
            raise ConfigError(f"mcr_label_limit must be an integer >= 1 or None, got {self.mcr_label_limit}")
        if self.certain_edge_limit is not None and (
            isinstance(self.certain_edge_limit, bool)
            or int(self.certain_edge_limit) != self.certain_edge_limit
            or self.certain_edge_limit < 0
        ):
            raise ConfigError(f"certain_edge_limit must be an integer >= 0 or None, got {self.certain_edge_limit}")
        if isinstance(self.frontier_cap, bool) or int(self.frontier_cap) != self.frontier_cap or self.frontier_cap < 1:
            raise ConfigError(f"frontier_cap must be an integer >= 1, got {self.frontier_cap}")


@dataclass
class SearchStats:
    """Counters and timings of one search. Times in seconds; search_time_s excludes simulation."""

    iterations: int = 0  # open-list pops
    expansions: int = 0  # state entries expanded
    distinct_states: int = 0  # distinct (v, X, Z) generated, start included
    rollouts: int = 0  # transitions simulated with physics (Transition.simulated)
    shortcuts: int = 0  # transitions answered by the contact-free shortcut
    cache_hits: int = 0  # transition look-ups answered from the cache
    failures: int = 0  # evaluated transitions that failed
    failure_kinds: dict[str, int] = field(default_factory=dict)  # failure reason -> count of those
    simulation_batches: int = 0
    lazy_reevaluations: int = 0  # entries re-pushed because their bound grew (states: cache; pending: edge label)
    frontier_computations: int = 0  # h_MCR / combined Pareto frontiers (re)computed
    frontier_merges: int = 0  # certain-label frontier sets merged by the cap
    frontier_truncations: int = 0  # h_MCR / combined computations cut at mcr_label_limit
    certain_skipped: bool = False  # the certain bound was not prepared (certain_edge_limit)
    certain_labels: int = 0  # edges whose certain label was prepared up front
    edge_labels: int = 0  # certain labels computed lazily, one per popped pending edge (EdgeCertainHeuristic)
    seeded: bool = False  # the search started from a given incumbent route (casco_search(incumbent=...))
    first_route_s: float | None = None  # search start to the first route held (the incumbent or a found one)
    prepare_time_s: float = 0.0  # setup before the first pop (edge lengths, certain labels, ...)
    first_simulation_s: float | None = None  # search start to the first transition evaluation
    search_time_s: float = 0.0
    simulation_time_s: float = 0.0
    heuristic_time_s: float = 0.0
    total_time_s: float = 0.0
    lower_bound: float = 0.0
    upper_bound: float = INF
    bounds: list[tuple[int, float, float]] = field(default_factory=list)  # (iteration, LB, UB) on change

    @property
    def evaluations(self) -> int:
        """Transitions evaluated by the model (rollouts + shortcuts)."""
        return self.rollouts + self.shortcuts


@dataclass
class SearchTrace:
    """Everything tests need to check admissibility and consistency (record_trace=True).

    ``bounds[state]`` lists every F value the heuristic gave that state (push, re-evaluations);
    ``transitions`` holds (s, edge, s', F(s), F(s')), both computed on the same cache snapshot
    right after the transition was looked up; ``pending`` holds (s, edge, F(s), F_pending)
    when a pending entry is pushed and ``resolved`` (s, edge, F_pending, s', F(s')) when it
    is answered (F_pending as pushed, F(s') on the cache at that moment).
    """

    arrangements: list[Arrangement]
    bounds: dict[State, list[float]] = field(default_factory=dict)
    transitions: list[tuple[State, Edge, State, float, float]] = field(default_factory=list)
    pending: list[tuple[State, Edge, float, float]] = field(default_factory=list)
    resolved: list[tuple[State, Edge, float, State, float]] = field(default_factory=list)


@dataclass
class SearchResult:
    """Outcome of a search.

    ``path`` is the vertex sequence (empty when no route was found); for its k-th edge,
    ``arrangements[k]`` is the predicted arrangement after it and ``direct[k]``/``cascade[k]``
    the bitmasks A_e/B_e. ``cost`` is what the search minimized (pay-once risk under
    cost_mode, Z0 excluded), ``risk`` the full pay-once risk of A|B along the route under
    the model (equal to cost in "full" mode), ``length`` the summed edge length.
    """

    status: str
    path: list[int]
    arrangements: list[Arrangement]
    direct: list[int]
    cascade: list[int]
    cost: float
    risk: float
    length: float
    paid: int  # final paid mask, Z0 included
    stats: SearchStats
    trace: SearchTrace | None = None

    @property
    def found(self) -> bool:
        """True if a route to the goal was found."""
        return bool(self.path)
