"""CaSCo search: optimal lazy best-first search over augmented states (v, X, Z), the paper's Algorithm 1.

Incremental formulation: one open list holds two kinds of entries,

- a *state* entry (v, X, Z) reached through simulated transitions only, keyed by
  f = F(s) (lower bound on the final paid risk, see heuristics.py) plus the secondary terms;
- a *pending* entry (s, e) for an out-edge e of an expanded state whose outcome from X is not
  cached: the unsimulated transition contributes its lower bound and no successor.

Popping the best pending entry simulates exactly that transition (the first unsimulated
transition of the minimum-lower-bound candidate route, as in Algorithm 1) and pushes its real
successor; re-searching from scratch is unnecessary because every other candidate's bound is
still in the open list. A goal reached through simulated transitions sets the upper bound UB;
the search stops when the smallest key in the open list is >= UB, which proves optimality
because every key is a lower bound on the routes through its entry.

Exactness: with lambda_length = 0 the key of a state is (risk(Z | U), length): risk of a mask,
computed by one function in a fixed order, so equal-risk routes compare equal and the route
returned is lexicographically optimal in (risk, length). The length heuristic is the roadmap
distance to the goal (admissible and consistent), so ties are resolved A*-style, not by luck.

Duplicate detection is on the full state and keeps the smallest g; since g's risk part is a
function of Z alone, "smaller g" means shorter. A state reached again more cheaply is
re-expanded (needed only when a heuristic's value grew between two expansions).

Growing heuristics (h_MCR, combined read the transition cache): a value computed earlier is
still a lower bound after the cache grew, so entries are pushed with a cheap (possibly stale)
bound and the exact current bound is computed when the entry is popped; if it grew, the entry
is re-pushed instead of expanded. Optimality needs only admissibility of every stored key.

Simple paths (``simple_paths=True``, the planner's default: the optimum is the best *simple*
start-goal path, docs/design.md): a route may not revisit a roadmap vertex. Revisits make the augmented space
infinite on real scenes (zero-weight objects and already-paid objects can be pushed for free,
so cycles give ever-new arrangements at equal cost). The state becomes (v, X, Z, C) where C is
the set of vertices reachable from v without revisiting (goals end routes, so they are not
passed through). The completions of a state are exactly the simple paths from v inside C, so
C replaces the visited set without loss (planning/simple_paths.py), and it is exact to
- prune a successor w whose C' = reach(w, C - {w}) contains no goal (a dead end),
- drop (v, X, Z, C2) at length g2 when (v, X, Z, C1) was reached with C1 a superset of C2 and
  g1 <= g2 (every completion of the first is one of the second at no greater length).
Every heuristic here ignores C (a relaxation: more routes), so it stays admissible and
consistent. Tests compare both modes with their brute force (walks: exhaustive search over
the augmented space; simple paths: enumeration of simple paths).

Incumbent (``casco_search(incumbent=path)``): a route known beforehand (the planner's whole-roadmap
mode passes the routes-union optimum) is evaluated under the model first and, if it succeeds,
is UB from the start; only strictly better routes replace it, so the stopping rule and its
proof are unchanged.

Risk-only stopping (``length_optimal=False``): stop when the smallest risk bound in the open
list is >= the incumbent's risk. The route is risk-optimal; the length part of the key only
orders the search. This avoids proving that no equal-risk route is shorter, which on MuJoCo
scenes (many zero-risk detours) costs most of the rollouts of a lexicographic search.

Note on h_MCR in this lazy setting: a state with an unsimulated out-edge has h_MCR = 0 and its
pending entries have f = g, exactly as under h = 0, and consistency forbids pruning any
ancestor of such a state below UB. So h_MCR changes which *simulated* states are expanded
but not which transitions get simulated (up to ties); the certain bound, which gives pending
entries a positive bound without simulation, is what saves rollouts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.objectsets import RiskTable
from casco_robot.scene import Arrangement
from planning.graph import RoadmapGraph, SearchInputError
from planning.heuristics import (
    INF,
    CertainHeuristic,
    EdgeCertainHeuristic,
    Heuristic,
    HMCRHeuristic,
    MaxHeuristic,
    make_heuristic,
)
from planning.lookahead import BatchLookahead
from planning.openlist import OpenEntry, OpenList, State
from planning.search_options import COST_MODES, STATUSES, SearchOptions, SearchResult, SearchStats, SearchTrace
from planning.simple_paths import SimplePathLabels
from planning.transition import Edge, SpeculatingModel, Transition, TransitionModel
from planning.transition_cache import Arrangements, Outcome, TransitionCache

# The options, counters and result live in planning.search_options, the cache in planning.transition_cache;
# importable from here too.
__all__ = [
    "COST_MODES",
    "STATUSES",
    "Outcome",
    "SearchOptions",
    "SearchResult",
    "SearchStats",
    "SearchTrace",
    "TransitionCache",
    "casco_search",
]


def _validate_inputs(
    graph: RoadmapGraph,
    model: TransitionModel,
    risks: ArrayLike,
    start: int,
    goal: int | Sequence[int],
    x0: Arrangement,
    paid: int,
) -> tuple[np.ndarray, set[int], int]:
    """The risks as an array, the goal vertices as a set and Z0 as an int; SearchInputError naming the
    first input that is not what ``casco_search`` documents (the types are checked at run time too)."""
    n = graph.num_vertices
    if not isinstance(model, TransitionModel):
        raise SearchInputError(f"model {type(model).__name__} does not implement the TransitionModel protocol")
    m = int(model.num_objects)
    r = np.asarray(risks, dtype=float)
    if r.shape != (m,):
        raise SearchInputError(f"risks has shape {r.shape}, expected ({m},) for the model's {m} objects")
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise SearchInputError(f"risks must be finite and >= 0, got {r.tolist()}")
    if isinstance(start, (bool, np.bool_)) or not isinstance(start, (int, np.integer)) or not 0 <= start < n:
        raise SearchInputError(f"start {start!r} is not a vertex (valid: 0..{n - 1})")
    goals_in = [goal] if isinstance(goal, (int, np.integer)) else list(goal)
    if not goals_in:
        raise SearchInputError("goal is an empty set of vertices")
    for g in goals_in:
        if isinstance(g, (bool, np.bool_)) or not isinstance(g, (int, np.integer)) or not 0 <= g < n:
            raise SearchInputError(f"goal vertex {g!r} is not a vertex (valid: 0..{n - 1})")
    if not isinstance(x0, Arrangement):
        raise SearchInputError(f"x0 must be an Arrangement, got {type(x0).__name__}")
    if len(x0) != m:
        raise SearchInputError(f"x0 has {len(x0)} objects, the model has {m}")
    if not isinstance(paid, (int, np.integer)) or paid < 0 or paid >> m:
        raise SearchInputError(f"paid (initial paid mask Z0) must be an int in [0, 2^{m}), got {paid!r}")
    return r, {int(g) for g in goals_in}, int(paid)


def casco_search(
    graph: RoadmapGraph | Sequence[Sequence[int]],
    model: TransitionModel,
    risks: ArrayLike,
    start: int,
    goal: int | Sequence[int],
    x0: Arrangement,
    *,
    paid: int = 0,
    options: SearchOptions | None = None,
    incumbent: Sequence[int] | None = None,
) -> SearchResult:
    """Find the route from ``start`` to ``goal`` minimizing pay-once risk under ``model`` (Algorithm 1).

    Args:
        graph: a RoadmapGraph or plain adjacency lists ``neighbors[u]``.
        model: the transition model (MuJoCo rollouts or synthetic).
        risks: r_i >= 0 per object, in scene order.
        start: start vertex; goal: a goal vertex or a collection of goal vertices.
        x0: arrangement at the start.
        paid: initial paid set Z0 as a bitmask (replanning: objects already displaced this
            episode; they are never charged again). Objects out of tolerance of the model's
            episode-start pose must be in it, or the certain bound is not sound.
        options: SearchOptions (defaults: h_MCR, no budget, batch 1).
        incumbent: a start-goal vertex path of ``graph`` known beforehand (e.g. the optimum of a
            subgraph). Its transitions are evaluated first (cached outcomes: no new rollouts) and,
            if it succeeds under the model, it is the initial upper bound UB: the search then only
            looks for strictly better routes, so "optimal" still means optimal on the whole graph
            and a budget stop returns a route at least as good as the incumbent. An incumbent
            that fails under the model is ignored (stats.seeded stays False).
    """
    options = options or SearchOptions()
    options.validate()
    graph = RoadmapGraph.of(graph)
    r, goals, paid = _validate_inputs(graph, model, risks, start, goal, x0, paid)
    search = _Search(graph, model, r, int(start), goals, x0, paid, options)
    if incumbent is not None:
        search.seed(incumbent)
    return search.run()


class _Search:
    """One run of Algorithm 1 (see the module docstring); ``casco_search`` validates the inputs."""

    def __init__(
        self,
        graph: RoadmapGraph,
        model: TransitionModel,
        risks: np.ndarray,
        start: int,
        goals: set[int],
        x0: Arrangement,
        paid: int,
        options: SearchOptions,
    ) -> None:
        self.t_begin = options.clock()
        self.graph, self.model, self.start, self.goals, self.opt = graph, model, start, goals, options
        self.stats = SearchStats()
        self.risk = RiskTable(risks.tolist(), paid)  # the r_i as floats, in scene order
        self.paid0 = paid
        self.full = options.cost_mode == "full"
        self.lam = float(options.lambda_length)
        self.hlen = graph.distance_to(goals)
        # Only edges into vertices that can still reach a goal can lie on a route; goals end routes.
        self.relevant_out = [
            () if u in goals else tuple(w for w in ws if self.hlen[w] < INF) for u, ws in enumerate(graph.neighbors)
        ]
        self.elen = {(u, w): graph.length(u, w) for u, ws in enumerate(self.relevant_out) for w in ws}
        self.arr = Arrangements()
        self.cache = TransitionCache(self.relevant_out)
        self.x0 = self.arr.intern(x0)
        self.m = int(model.num_objects)
        self.simple = bool(options.simple_paths)
        self.goal_mask = sum(1 << g for g in goals)
        self.paths = SimplePathLabels(self.relevant_out, self.goal_mask) if self.simple else None
        # Speculation (a model with rollout threads): before each evaluation the search names the
        # transitions it will likely ask for next; the model may simulate them meanwhile. The search
        # asks for exactly what it would without, so its order and result do not change. The first
        # guesses (the start's out-edges) go out before the heuristic prepares its labels.
        self.speculating = model if isinstance(model, SpeculatingModel) and model.threads > 1 else None
        self.free_known: dict[tuple[int, Edge], bool] = {}  # the model's contact-free verdicts the dives asked for
        if self.speculating is not None and start not in goals:
            c0 = self.paths.successor_reach(start, (1 << graph.num_vertices) - 1) if self.paths is not None else 0
            # the heuristic's preparation takes a while: enough guesses to keep a thread busy meanwhile
            self.speculating.speculate(self._dive([(self.x0, c0, self._out_edges(start, c0))], set(), most=8), depth=8)
        self.h: Heuristic = self._make_heuristic(options)
        # a bound whose pending entries are pushed with a cheap bound and raised when first popped
        self.lazy_pending = bool(getattr(self.h, "lazy_pending", False))
        self.quick_pending: Callable[[int, int, int, Edge], float] | None = (
            getattr(self.h, "quick_pending_bound", None) if self.lazy_pending else None
        )
        self.trace = SearchTrace(self.arr.items) if options.record_trace else None
        self.lookahead = BatchLookahead(self, options.batch_size) if options.batch_size > 1 else None
        self.ub = (INF, INF)
        self.best_goal: State | None = None
        self.seed_chain: list[tuple[Edge, Outcome]] | None = None  # the incumbent's edges while it is the best
        self.stats.prepare_time_s = options.clock() - self.t_begin

    def seed(self, path: Sequence[int]) -> None:
        """Evaluate the incumbent route ``path`` under the model and, if it succeeds, make it UB."""
        try:
            path = [int(v) for v in path]
        except (TypeError, ValueError):
            raise SearchInputError(f"incumbent must be a sequence of vertices, got {path!r}") from None
        if not path or path[0] != self.start or path[-1] not in self.goals:
            raise SearchInputError(f"incumbent {path} does not lead from the start {self.start} to a goal")
        if any(v in self.goals for v in path[:-1]) or (self.simple and len(set(path)) != len(path)):
            raise SearchInputError(f"incumbent {path} passes through a goal or revisits a vertex")
        x, z, g, chain = self.x0, self.paid0, 0.0, []
        for u, w in zip(path[:-1], path[1:]):
            if w not in self.relevant_out[u]:
                raise SearchInputError(f"incumbent edge {(u, w)} is not an edge of the graph toward a goal")
            out = self.cache.get(x, u, w)
            if out is None:
                self._record_outcome(x, (u, w), self.model.simulate(self.arr.items[x], (u, w)))
                out = self.cache.outcome(x, u, w)
            if out.failure is not None:
                return  # not a route under this model: search without it
            z |= self._charged(out)
            g += self.elen[(u, w)]
            x = out.next_x
            chain.append(((u, w), out))
        key = (self.risk(z) + self.lam * g, g)
        if key < self.ub:
            self._new_incumbent(key, None)
            self.seed_chain = chain
            self.stats.seeded = True

    def _new_incumbent(self, key: tuple[float, float], goal_state: State | None) -> None:
        """A better route: UB = key; goal_state None means the seeded incumbent."""
        self.ub, self.best_goal = key, goal_state
        self.seed_chain = None
        if self.stats.first_route_s is None:
            self.stats.first_route_s = self.opt.clock() - self.t_begin

    def _make_heuristic(self, o: SearchOptions) -> Heuristic:
        """The search's bound (planning.heuristics.make_heuristic), its label preparation counted."""
        prepared = make_heuristic(
            o.heuristic,
            self.risk,
            self.cache,
            self.relevant_out,
            self.goals,
            self._certain_label,
            charge_displaced=self.full,
            certain_edge_limit=o.certain_edge_limit,
            frontier_cap=o.frontier_cap,
            mcr_label_limit=o.mcr_label_limit,
        )
        self.stats.certain_skipped = prepared.certain_skipped
        self.stats.certain_labels = prepared.certain_labels
        return prepared.heuristic

    def _certain_label(self, e: Edge) -> int:
        """model.certain_direct(e), checked to be a mask of the model's objects."""
        lab = int(self.model.certain_direct(e))
        if lab < 0 or lab >> int(self.model.num_objects):
            raise SearchInputError(
                f"model.certain_direct({e}) = {lab} is not a mask of {self.model.num_objects} objects"
            )
        return lab

    # -- heuristic calls, timed -----------------------------------------------------------
    def _state_bound(self, s: State) -> float:
        t = time.perf_counter()
        value = self.h.state_bound(s[0], s[1], s[2])
        self.stats.heuristic_time_s += time.perf_counter() - t
        if self.trace is not None:
            self.trace.bounds.setdefault(s, []).append(value)
        return value

    def _quick_bound(self, s: State) -> float:
        # Cache-reading bounds are computed exactly only when an entry is popped: a state pushed
        # but never popped (pruned at the end, out of budget) never pays for its frontier.
        if not self.h.dynamic:
            return self._state_bound(s)
        t = time.perf_counter()
        value = self.h.quick_bound(s[0], s[1], s[2])
        self.stats.heuristic_time_s += time.perf_counter() - t
        if self.trace is not None:
            self.trace.bounds.setdefault(s, []).append(value)
        return value

    def _pending_bound(self, s: State, e: Edge, quick: bool = False) -> float:
        t = time.perf_counter()
        if quick and self.quick_pending is not None:
            value = self.quick_pending(s[0], s[1], s[2], e)
        else:
            value = self.h.pending_bound(s[0], s[1], s[2], e)
        self.stats.heuristic_time_s += time.perf_counter() - t
        return value

    # -- Algorithm 1 -------------------------------------------------------------------------
    def run(self) -> SearchResult:
        """The paper's Algorithm 1, incrementally: pop the open entry with the smallest lower bound;
        a state entry is expanded (its cached out-edges give successors, the others pending
        entries), a pending entry is simulated (with batching, together with the next best ones);
        a goal reached through simulated transitions lowers the upper bound UB; stop when the
        smallest bound in the open list cannot beat UB."""
        o, st = self.opt, self.stats
        all_vertices = (1 << self.graph.num_vertices) - 1
        c0 = self.paths.successor_reach(self.start, all_vertices) if self.paths is not None else 0
        s0: State = (self.start, self.x0, self.paid0, c0)
        if self.paths is not None:
            self.paths.insert(s0[:3], c0, 0.0)
        self.best_g: dict[State, float] = {s0: 0.0}
        self.parent: dict[State, tuple[State, Edge]] = {}
        self.expanded: dict[State, float] = {}
        self.open = OpenList()
        self.lb = 0.0
        status = None
        if self.start in self.goals:
            self._new_incumbent((0.0, 0.0), s0)
        elif self.hlen[self.start] < INF and (not self.simple or c0 & self.goal_mask):
            f = self._quick_bound(s0)
            if f < INF:
                self._push_state(f, 0.0, s0)
        deadline = None if o.time_budget_s is None else self.t_begin + o.time_budget_s
        self._record_bounds()
        while self.open:
            if deadline is not None and o.clock() >= deadline:
                status = "budget"
                break
            entry = self.open.pop()
            st.iterations += 1
            if self._beyond_ub(entry.key, entry.length_key):
                self.open.clear()  # every other entry's bound is at least as large: UB is optimal
                break
            s, g = entry.state, entry.g
            if g > self.best_g[s]:
                continue  # stale: the state was reached more cheaply since
            if not entry.pending:
                if self.h.dynamic:
                    f_now = self._state_bound(s)
                    if f_now > entry.risk_bound:  # the bound grew with the cache: queue again
                        st.lazy_reevaluations += 1
                        self._push_state(f_now, g, s)
                        continue
                if self.expanded.get(s, INF) <= g:
                    continue
                self._raise_lb(entry.key)
                self.expanded[s] = g
                self._expand(s, g)
            else:
                self._raise_lb(entry.key)
                e = entry.pending_edge
                out = self.cache.get(s[1], e[0], e[1])
                if out is not None:  # answered since it was pushed (by a batch)
                    st.cache_hits += 1
                    if out.failure is None:
                        self._generate(s, g, e, out, entry.risk_bound)
                else:
                    if self.lazy_pending:
                        f_now = self._pending_bound(s, e)
                        if f_now > entry.risk_bound:  # the edge's own bound, first computed now: queue again
                            st.lazy_reevaluations += 1
                            if self.trace is not None:
                                self.trace.pending.append((s, e, self.h.state_bound(s[0], s[1], s[2]), f_now))
                            self._push_pending(f_now, g, s, e)
                            continue
                    self._simulate(entry)
        if self.speculating is not None:
            self.speculating.end_speculation()
        if status is None:
            status = "optimal" if self._has_route() else "no path"
            if self._has_route():
                self.lb = max(self.lb, self.ub[0])
        self._record_bounds()
        return self._result(status)

    # -- the steps of Algorithm 1 ------------------------------------------------------------
    def _push_state(self, fr: float, g: float, s: State) -> None:
        """Queue state s (route length g) with risk bound fr."""
        self._push(fr, g + self.hlen[s[0]], False, s, g, None)

    def _push_pending(self, fr: float, g: float, s: State, e: Edge) -> None:
        """Queue the unsimulated edge e out of state s with its lower bound fr."""
        self._push(fr, g + self.elen[e] + self.hlen[e[1]], True, s, g, e)

    def _push(self, fr: float, sec: float, pending: bool, s: State, g: float, e: Edge | None) -> None:
        key = fr + self.lam * sec
        if self._beyond_ub(key, sec):
            return  # upper-bound pruning
        self.open.push(key, sec, pending, s, g, e, fr)

    def _expand(self, s: State, g: float) -> None:
        """Successors through cached out-edges of s; a pending entry for every uncached one."""
        st = self.stats
        st.expansions += 1
        v, x, z, c = s
        for w in self.relevant_out[v]:
            if self.paths is not None and not self.paths.may_enter(w, c):
                continue
            e = (v, w)
            out = self.cache.get(x, v, w)
            if out is None:
                fp = self._pending_bound(s, e, quick=True)
                if self.trace is not None:
                    self.trace.pending.append((s, e, self.h.state_bound(s[0], s[1], s[2]), fp))
                if fp < INF:
                    self._push_pending(fp, g, s, e)
            else:
                st.cache_hits += 1
                if out.failure is None:
                    self._generate(s, g, e, out)

    def _charged(self, out: Outcome) -> int:
        """What a path pays for an outcome: its direct and cascade sets, only the direct one in
        cost mode "direct_only"."""
        return out.direct | out.cascade if self.full else out.direct

    def _generate(self, s: State, g: float, e: Edge, out: Outcome, pending_bound: float | None = None) -> None:
        """The successor of s through the answered edge e: pay for what it displaced, keep it if it
        is new or shorter, update UB at a goal, else queue it."""
        charged = self._charged(out)
        w = e[1]
        c2 = self.paths.successor_reach(w, s[3]) if self.paths is not None else 0
        s2: State = (w, out.next_x, s[2] | charged, c2)
        g2 = g + self.elen[e]
        if self.trace is not None:
            f2 = self.h.state_bound(s2[0], s2[1], s2[2])
            self.trace.transitions.append((s, e, s2, self.h.state_bound(s[0], s[1], s[2]), f2))
            if pending_bound is not None:
                self.trace.resolved.append((s, e, pending_bound, s2, f2))
        if self.paths is not None:
            retired = self.paths.insert(s2[:3], c2, g2)
            if retired is None:
                return  # dominated by a label with a superset of reachable vertices, no longer
            for c in retired:
                self.best_g[(s2[0], s2[1], s2[2], c)] = -INF  # its open entries become stale
        else:
            old = self.best_g.get(s2)
            if old is not None and g2 >= old:
                return
        self.best_g[s2] = g2
        self.parent[s2] = (s, e)
        if w in self.goals:
            key = (self.risk(s2[2]) + self.lam * g2, g2)
            if key < self.ub:
                self._new_incumbent(key, s2)
                self._record_bounds()
                if self.opt.on_iteration is not None:
                    self.opt.on_iteration(self._live_stats())
            return
        fr = self._quick_bound(s2)
        if fr < INF:
            self._push_state(fr, g2, s2)

    def _simulate(self, first: OpenEntry) -> None:
        """Simulate the pending entry ``first`` (with batching, with the next best pending entries)
        and generate the successors."""
        st = self.stats
        if st.first_simulation_s is None:
            st.first_simulation_s = self.opt.clock() - self.t_begin
        batch = self.lookahead.collect(first) if self.lookahead is not None else [first]
        if not batch:
            return  # the model answered ``first`` without physics
        queries = [(self.arr.items[ent.state[1]], ent.pending_edge) for ent in batch]
        t = time.perf_counter()
        if self.speculating is not None:
            self.speculating.speculate(self._likely_next({(ent.state[1], ent.pending_edge) for ent in batch}))
        results: list[Transition] = (
            self.model.simulate_batch(queries) if len(queries) > 1 else [self.model.simulate(*queries[0])]
        )
        st.simulation_time_s += time.perf_counter() - t
        st.simulation_batches += 1
        if len(results) != len(queries):
            raise SearchInputError(
                f"model.simulate_batch returned {len(results)} transitions for {len(queries)} queries"
            )
        for ent, tr in zip(batch, results):
            self._record_outcome(ent.state[1], ent.pending_edge, tr)
        self._finish(batch)

    def _out_edges(self, v: int, c: int) -> list[Edge]:
        """The out-edges of v an expansion with reachable mask c queues (simple paths: into C only)."""
        paths = self.paths
        return [(v, w) for w in self.relevant_out[v] if paths is None or paths.may_enter(w, c)]

    def _likely_next(self, now: set, entries: int = 8) -> list[tuple[Arrangement, Edge]]:
        """Uncached transitions the search will likely evaluate after the ones ``now`` evaluated, best
        first: the edges of the best open entries below UB in key order (a pending entry's own edge, a
        state entry's out-edges as its expansion would queue them). Only a guess: speculation."""
        seeds = []
        for ent in self.open.smallest(entries):
            if self._beyond_ub(ent.key, ent.length_key):
                break
            if ent.g > self.best_g[ent.state]:
                continue
            v, x, _, c = ent.state
            if ent.pending:
                seeds.append((x, c, [ent.pending_edge]))
            elif self.expanded.get(ent.state, INF) > ent.g:
                seeds.append((x, c, self._out_edges(v, c)))
        return self._dive(seeds, now)

    def _dive(self, seeds: list, now: set, most: int = 6, tests: int = 24) -> list[tuple[Arrangement, Edge]]:
        """Up to ``most`` uncached transitions needing physics from ``seeds`` ((arrangement id, reachable
        mask, edges), best first). Through an edge the model calls contact-free (X unchanged, nothing
        paid) the search will dive on, so the out-edges of its end vertex come next, depth first. At most
        ``tests`` new contact-free tests per call (the model remembers them for the search's own request,
        the search in ``free_known`` for the next dive)."""
        out: list[tuple[Arrangement, Edge]] = []
        seen = set(now)
        free = getattr(self.model, "contact_free", None)
        budget = tests
        for seed in seeds:
            stack = [(seed[0], seed[1], list(seed[2]))]
            while stack and len(out) < most:
                x, c, todo = stack[-1]
                if not todo:
                    stack.pop()
                    continue
                e = todo.pop(0)
                if (x, e) in seen or self.cache.get(x, e[0], e[1]) is not None:
                    continue
                seen.add((x, e))
                arr = self.arr.items[x]
                known = self.free_known.get((x, e))
                if known is None and free is not None and budget > 0:
                    budget -= 1
                    known = self.free_known[(x, e)] = bool(free(arr, e))
                if known:
                    w = e[1]
                    if w not in self.goals:
                        c2 = self.paths.successor_reach(w, c) if self.paths is not None else 0
                        stack.append((x, c2, self._out_edges(w, c2)))
                    continue
                out.append((arr, e))
            if len(out) >= most:
                break
        return out

    def _answer(self, ent: OpenEntry, tr: Transition) -> None:
        """A pending entry answered without physics (the look-ahead's shortcut answers)."""
        self._record_outcome(ent.state[1], ent.pending_edge, tr)
        self._finish([ent])

    def _record_outcome(self, x: int, e: Edge, tr: Transition) -> None:
        """Count and cache the model's answer for edge ``e`` from arrangement id ``x``."""
        st = self.stats
        if tr.simulated:
            st.rollouts += 1
        else:
            st.shortcuts += 1
        if tr.failure is None:
            if tr.arrangement is None or len(tr.arrangement) != self.m:
                raise SearchInputError(
                    f"model returned a successful transition for edge {e} without a valid "
                    f"arrangement of {self.m} objects"
                )
            out = Outcome(self.arr.intern(tr.arrangement), int(tr.direct), int(tr.cascade), None, tr.simulated)
        else:
            st.failures += 1
            st.failure_kinds[tr.failure] = st.failure_kinds.get(tr.failure, 0) + 1
            out = Outcome(-1, 0, 0, tr.failure, tr.simulated)
        self.cache.put(x, e[0], e[1], out)

    def _finish(self, batch: list[OpenEntry]) -> None:
        """Generate the successors of answered entries, then record bounds and report progress."""
        for ent in batch:
            s, e = ent.state, ent.pending_edge
            out = self.cache.outcome(s[1], e[0], e[1])
            if out.failure is None:
                self._generate(s, ent.g, e, out, ent.risk_bound)
        self._record_bounds()
        if self.opt.on_iteration is not None:
            self.opt.on_iteration(self._live_stats())

    def _has_route(self) -> bool:
        return self.best_goal is not None or self.seed_chain is not None

    def _beyond_ub(self, k0: float, k1: float) -> bool:
        """An entry with this key cannot lead to a better route than the incumbent."""
        if self.opt.length_optimal:
            return (k0, k1) >= self.ub
        return k0 >= self.ub[0]

    # -- bookkeeping -------------------------------------------------------------------------
    def _raise_lb(self, f: float) -> None:
        # The popped key is the smallest lower bound in the open list; earlier ones stay valid.
        if f > self.lb:
            self.lb = min(f, self.ub[0])
            self._record_bounds()

    def _record_bounds(self) -> None:
        b = self.stats.bounds
        item = (self.stats.iterations, self.lb, self.ub[0])
        if not b or b[-1][1:] != item[1:]:
            b.append(item)

    def _live_stats(self) -> SearchStats:
        st = self.stats
        st.distinct_states = len(self.best_g)
        st.lower_bound, st.upper_bound = self.lb, self.ub[0]
        st.total_time_s = self.opt.clock() - self.t_begin
        st.search_time_s = st.total_time_s - st.simulation_time_s
        if isinstance(self.h, EdgeCertainHeuristic):
            st.edge_labels = len(self.h.labels)
        parts = self.h.parts if isinstance(self.h, MaxHeuristic) else [self.h]
        for p in parts:
            if isinstance(p, HMCRHeuristic):
                st.frontier_computations = p.frontier_computations
                st.frontier_truncations = p.truncations
                if p.suffix is not None:
                    st.frontier_merges = p.suffix.merges
            elif isinstance(p, CertainHeuristic):
                st.frontier_merges = p.merges
        return st

    def _result(self, status: str) -> SearchResult:
        st = self._live_stats()
        chain = self.seed_chain  # the route's (edge, outcome) pairs: the seeded incumbent's ...
        if chain is None and self.best_goal is not None:  # ... or the found route's, through the parents
            states, edges = [self.best_goal], []
            while states[-1] in self.parent:
                prev, e = self.parent[states[-1]]
                states.append(prev)
                edges.append(e)
            chain = [(e, self.cache.outcome(s[1], e[0], e[1])) for s, e in zip(reversed(states), reversed(edges))]
        path, arrs, direct, cascade = [], [], [], []
        paid, full_paid, length = self.paid0, self.paid0, 0.0
        if chain is not None:
            path = [self.start] + [e[1] for e, _ in chain]
            for e, out in chain:
                arrs.append(self.arr.items[out.next_x])
                direct.append(out.direct)
                cascade.append(out.cascade)
                full_paid |= out.direct | out.cascade
                paid |= self._charged(out)
                length += self.elen[e]
        cost = self.risk(paid) if path else INF
        risk = self.risk(full_paid) if path else INF
        return SearchResult(
            status=status,
            path=path,
            arrangements=arrs,
            direct=direct,
            cascade=cascade,
            cost=cost,
            risk=risk,
            length=length if path else INF,
            paid=paid,
            stats=st,
            trace=self.trace,
        )
