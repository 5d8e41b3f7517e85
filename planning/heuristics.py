"""Lower bounds for the CaSCo search: zero, the paper's h_MCR, the certain-displacement bound, max, combined.

Every heuristic here answers in terms of the *final paid risk*: ``state_bound(v, x, z)`` is a
lower bound F on ``risk(Z_goal)`` over every completion from state (v, x, z), so
h(s) = F(s) - g(s) with g(s) = risk(z). Working with masks instead of differences keeps the
arithmetic exact: F(s) = risk(z | U) for some set U, and the pay-once cost of a route is
risk(final mask) computed by the same function, so ties between routes are decided
without floating-point drift. With that convention

- admissible  <=>  F(s) <= min over completions of risk(Z_goal),
- consistent  <=>  F(s) <= F(s') on every transition s -> s' (since c(s, s') = g(s') - g(s)).

``pending_bound(v, x, z, e)`` bounds the completions that start with the not yet simulated
edge e; it must satisfy state_bound(s) <= pending_bound(s, e) <= state_bound(s') for the
successor s' that simulating e will produce.

Heuristics that read the transition cache (h_MCR, combined) can only grow as the cache grows
(a cached failure removes routes, a cached outcome replaces a zero suffix by a real set), so
values stored in the open list stay valid lower bounds; the search re-evaluates them lazily.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol

from casco_robot.errors import ConfigError
from casco_robot.objectsets import RiskTable
from planning.transition import Edge

INF = float("inf")

HEURISTICS = ("zero", "mcr", "certain", "max", "combined")


class Heuristic(Protocol):
    """What the search asks of a bound (all of them answer in final paid risk, see above)."""

    name: str
    dynamic: bool  # True when bounds may grow with the transition cache (re-evaluate on pop)

    def state_bound(self, v: int, x: int, z: int) -> float:
        """F(s): a lower bound on the final paid risk of every completion of state (v, x, z)."""
        ...

    def quick_bound(self, v: int, x: int, z: int) -> float:
        """A cheap admissible bound <= state_bound (e.g. a value from before the cache grew)."""
        ...

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """A lower bound on the completions of (v, x, z) that start with the unsimulated ``edge``."""
        ...


class CachedOutcome(Protocol):
    """A cached transition as the heuristics read it (planning.transition_cache.Outcome)."""

    next_x: int  # the successor's arrangement id
    direct: int
    cascade: int
    failure: str | None


class CacheView(Protocol):
    """What the cache-reading heuristics need from the search's transition cache."""

    listeners: list[Callable[[int, int, bool], None]]  # told (u, x, closed) when an edge out of (u, x) is cached

    def get(self, x: int, u: int, w: int) -> CachedOutcome | None:
        """The cached outcome (next_x, direct, cascade, failure) of edge (u, w) from x, or None."""
        ...

    def is_open(self, u: int, x: int) -> bool:
        """True if some goal-reachable out-edge of u is not cached at x."""
        ...


def _dominated(mask: int, family: Sequence[int]) -> bool:
    """True if some set of ``family`` is a subset of ``mask``."""
    for t in family:
        if t & ~mask == 0:
            return True
    return False


def _insert_minimal(family: list[int], mask: int) -> bool:
    """Insert ``mask`` into a subset-minimal family; False if it was dominated."""
    if _dominated(mask, family):
        return False
    family[:] = [t for t in family if mask & ~t != 0]
    family.append(mask)
    return True


class ZeroHeuristic:
    """h = 0: CaSCo-Dijkstra."""

    name = "zero"
    dynamic = False

    def __init__(self, risk: RiskTable) -> None:
        self.risk = risk

    def state_bound(self, v: int, x: int, z: int) -> float:
        """risk(z): h = 0."""
        return self.risk(z)

    quick_bound = state_bound

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """risk(z): h = 0."""
        return self.risk(z)


class CertainHeuristic:
    """Weighted-MCR bound over arrangement-independent *certain* labels (no simulation needed).

    ``labels[(u, w)]`` = model.certain_direct((u, w)): objects that must be displaced on the
    edge if still within tolerance of their episode-start pose when it begins. An unpaid
    object is still there (leaving tolerance would have put it in a displaced set, hence in
    Z), so along any route risk(Z_goal) >= risk(z | union of labels). The subset-minimal
    label unions per vertex toward the goal are computed once by a backward fixpoint; when a
    frontier exceeds ``cap`` two of its sets are replaced by their intersection (a subset,
    so still a lower bound), and the change is propagated like any other, so the final
    frontiers stay consistent along every edge.
    """

    name = "certain"
    dynamic = False

    def __init__(
        self,
        neighbors: Sequence[Sequence[int]],
        goals: set[int],
        labels: dict[tuple[int, int], int],
        risk: RiskTable,
        cap: int = 64,
    ) -> None:
        if cap < 1:
            raise ConfigError(f"frontier_cap must be >= 1, got {cap}")
        self.risk = risk
        self.labels = labels
        self.cap = cap
        self.merges = 0
        n = len(neighbors)
        pred: list[list[int]] = [[] for _ in range(n)]
        for u, ws in enumerate(neighbors):
            for w in ws:
                pred[w].append(u)
        frontier: list[list[int]] = [[] for _ in range(n)]
        work: list[tuple[int, int]] = []
        for g in goals:
            frontier[g] = [0]
            work.append((g, 0))
        while work:
            w, s = work.pop()
            if s not in frontier[w]:
                continue  # superseded since it was queued
            for u in pred[w]:
                if u in goals:
                    continue  # routes end at the first goal vertex
                new = self._add(frontier[u], labels.get((u, w), 0) | s)
                if new is not None:
                    work.append((u, new))
        self.frontier = frontier
        self._state_memo: dict[tuple[int, int], float] = {}
        self._pending_memo: dict[tuple[int, int, int], float] = {}

    def _add(self, family: list[int], cand: int) -> int | None:
        if not _insert_minimal(family, cand):
            return None
        if len(family) <= self.cap:
            return cand
        # Merge the pair whose intersection keeps the most risk: loosest bound lost least.
        best, pair = -1.0, (0, 1)
        for i in range(len(family)):
            for j in range(i + 1, len(family)):
                value = self.risk(family[i] & family[j])
                if value > best:
                    best, pair = value, (i, j)
        meet = family[pair[0]] & family[pair[1]]
        self.merges += 1
        family[:] = [t for t in family if meet & ~t != 0]
        family.append(meet)
        return meet

    def state_bound(self, v: int, x: int, z: int) -> float:
        """min over v's certain-label frontier of risk(z | labels) (memoized per (v, z))."""
        key = (v, z)
        value = self._state_memo.get(key)
        if value is None:
            value = min((self.risk(z | s) for s in self.frontier[v]), default=INF)
            self._state_memo[key] = value
        return value

    def quick_bound(self, v: int, x: int, z: int) -> float:
        """The same as :meth:`state_bound` (the bound does not read the cache)."""
        return self.state_bound(v, x, z)

    def edge_bound(self, u: int, w: int, z: int) -> float:
        """Bound over routes whose next edge is (u, w)."""
        key = (u, w, z)
        value = self._pending_memo.get(key)
        if value is None:
            zl = z | self.labels.get((u, w), 0)
            value = min((self.risk(zl | s) for s in self.frontier[w]), default=INF)
            self._pending_memo[key] = value
        return value

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """The bound over routes whose next edge is ``edge``."""
        return self.edge_bound(edge[0], edge[1], z)


class EdgeCertainHeuristic:
    """The certain bound without its suffix, one edge at a time: F(s) = risk(z), and a pending edge e is
    bounded by risk(z | label(e)) with label(e) = model.certain_direct(e), computed when the entry
    is first popped (``lazy_pending``: pushed with risk(z), raised before any simulation).

    Why it holds: an unpaid object is still within tolerance of its episode-start pose (else it
    would be in a displaced set, hence in Z), so the objects of label(e) not in z are displaced on
    e and z' >= z | label(e). So risk(z) <= F_pending <= risk(z') = F(s'): admissible and
    consistent. It needs no label up front (CertainHeuristic's backward fixpoint needs them all),
    so it is the certain bound of graphs too large to label before the first rollout; one label
    (a sweep and an overlap test, milliseconds) saves the rollout of an edge that would certainly
    displace a risky object.
    """

    name = "certain-edge"
    dynamic = False
    lazy_pending = True

    def __init__(self, label_of: Callable[[Edge], int], risk: RiskTable) -> None:
        self.label_of = label_of
        self.risk = risk
        self.labels: dict[tuple[int, int], int] = {}

    def state_bound(self, v: int, x: int, z: int) -> float:
        """risk(z)."""
        return self.risk(z)

    quick_bound = state_bound

    def quick_pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """risk(z): what a pending entry is pushed with before its label is known."""
        return self.risk(z)

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """risk(z | label(edge)); the label is computed on first use and kept."""
        lab = self.labels.get(edge)
        if lab is None:
            lab = self.labels[edge] = self.label_of(edge)
        return self.risk(z | lab)


class HMCRHeuristic:
    """h_MCR of the paper: a bound over simulator-predicted evolution through the transition cache,
    with a Pareto frontier per (v, X). (The static MCR of the baselines is planning/static_mcr.py.)

    ``charge="direct"``, ``suffix=None`` is the paper's h_MCR: min over roadmap routes of the
    risk of the unpaid objects directly displaced along the cached evolution, zero beyond the
    first unsimulated transition. The frontier P(v, X) of subset-minimal direct sets does
    not depend on Z and is reused across paid sets; it is found by forward label-setting
    over the cached region and memoized until a node it ended at becomes fully cached (the
    only event that can change it, since cached outcomes never change).

    ``charge="displaced"`` with ``suffix=CertainHeuristic`` is this project's "combined"
    bound: cached transitions charge all of Y_e = A_e | B_e (c(s, s') charges Y_e too, so
    consistency still holds) and the suffix beyond the first unsimulated edge is the certain
    bound of that edge instead of zero. Its frontier depends on *which* edges of an open node
    are cached, so any new cached edge there invalidates.
    """

    def __init__(
        self,
        cache: CacheView,
        relevant_out: Sequence[Sequence[int]],
        goals: set[int],
        risk: RiskTable,
        *,
        charge: str = "direct",
        suffix: CertainHeuristic | None = None,
        name: str = "mcr",
        label_limit: int | None = None,
    ) -> None:
        if label_limit is not None and label_limit < 1:
            raise ConfigError(f"label_limit must be >= 1 or None, got {label_limit}")
        if charge not in ("direct", "displaced"):
            raise ConfigError(f"charge must be 'direct' or 'displaced', got {charge!r}")
        self.name = name
        self.dynamic = True
        self.cache = cache
        self.relevant_out = relevant_out
        self.goals = goals
        self.risk = risk
        self.charge_displaced = charge == "displaced"
        self.suffix = suffix
        self._memo: dict[tuple[int, int], list[int]] = {}
        self._stale: dict[tuple[int, int], list[int]] = {}  # invalidated frontiers: still lower bounds
        self._deps: dict[tuple[int, int], list[tuple[int, int]]] = {}
        self._exits: dict[tuple[int, int], list[int]] = {}
        self.label_limit = label_limit
        self.frontier_computations = 0
        self.labels_created = 0
        self.truncations = 0

    # -- cache events ---------------------------------------------------------------
    def on_cached(self, u: int, x: int, closed: bool) -> None:
        """The search cached an edge out of node (u, x); ``closed`` if that was its last uncached one."""
        if self.suffix is None and not closed:
            return  # an open node stays a zero-suffix terminal: nothing depending on it changes
        self._exits.pop((u, x), None)
        for key in self._deps.pop((u, x), ()):
            fam = self._memo.pop(key, None)
            if fam is not None:
                self._stale[key] = fam

    # -- bounds -----------------------------------------------------------------------
    def _exit_sets(self, u: int, x: int) -> list[int]:
        """Suffix sets for leaving open node (u, x) through one of its unsimulated edges."""
        if self.suffix is None:
            return [0]
        fam = self._exits.get((u, x))
        if fam is None:
            fam = []
            for w in self.relevant_out[u]:
                if self.cache.get(x, u, w) is None:
                    lab = self.suffix.labels.get((u, w), 0)
                    for s in self.suffix.frontier[w]:
                        _insert_minimal(fam, lab | s)
            self._exits[(u, x)] = fam
        return fam

    def frontier(self, v: int, x: int) -> list[int]:
        """Subset-minimal charged sets over routes from (v, x) (empty list: no feasible route)."""
        key = (v, x)
        fam = self._memo.get(key)
        if fam is not None:
            return fam
        self.frontier_computations += 1
        deps: list[tuple[int, int]] = []
        terminals: list[int] = []
        labels: dict[tuple[int, int], list[int]] = {key: [0]}
        heap = [(0, 0, v, x, 0)]
        counter = 1
        cache, goals, relevant_out = self.cache, self.goals, self.relevant_out
        budget = self.label_limit if self.label_limit is not None else -1
        while heap:
            if budget == 0:
                # Too large to finish: every unfinished label is itself a lower bound on the routes
                # through it (sets only grow along a route), so keep them as frontier sets. The
                # result stays admissible (forever: the cache only adds to routes), not
                # necessarily consistent, which the search tolerates by re-expanding states.
                self.truncations += 1
                for _, _, u, y, acc in heap:
                    if acc in labels[(u, y)]:
                        _insert_minimal(terminals, acc)
                break
            _, _, u, y, acc = heapq.heappop(heap)
            if acc not in labels[(u, y)] or _dominated(acc, terminals):
                continue
            if u in goals:
                _insert_minimal(terminals, acc)
                if acc == 0:
                    break  # the empty set dominates everything still queued
                continue
            if cache.is_open(u, y):
                deps.append((u, y))
                for s in self._exit_sets(u, y):
                    _insert_minimal(terminals, acc | s)
                if self.suffix is None:
                    if acc == 0:
                        break
                    continue  # zero suffix dominates every continuation through cached edges
            for w in relevant_out[u]:
                out = cache.get(y, u, w)
                if out is None or out.failure is not None:
                    continue
                nxt = acc | (out.direct | out.cascade if self.charge_displaced else out.direct)
                if _dominated(nxt, terminals):
                    continue
                node = (w, out.next_x)
                fam_n = labels.setdefault(node, [])
                if not _insert_minimal(fam_n, nxt):
                    continue
                self.labels_created += 1
                budget -= 1
                heapq.heappush(heap, (nxt.bit_count(), counter, w, out.next_x, nxt))
                counter += 1
        self._memo[key] = terminals
        self._stale.pop(key, None)
        for node in deps:
            self._deps.setdefault(node, []).append(key)
        return terminals

    def state_bound(self, v: int, x: int, z: int) -> float:
        """min over the frontier P(v, x) of risk(z | P): h_MCR on the cache as it is now."""
        risk = self.risk
        return min((risk(z | s) for s in self.frontier(v, x)), default=INF)

    def quick_bound(self, v: int, x: int, z: int) -> float:
        """The memoized frontier even if invalidated since (h only grows with the cache), else the
        cache-free part (zero, or the certain bound of the combined heuristic)."""
        fam = self._memo.get((v, x))
        if fam is None:
            fam = self._stale.get((v, x))
        if fam is None:
            return self.suffix.state_bound(v, x, z) if self.suffix is not None else self.risk(z)
        risk = self.risk
        return min((risk(z | s) for s in fam), default=INF)

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """risk(z) (zero beyond the first unsimulated edge), or the certain bound of ``edge`` when combined."""
        if self.suffix is None:
            return self.risk(z)
        return self.suffix.edge_bound(edge[0], edge[1], z)


class MaxHeuristic:
    """Pointwise maximum of admissible, consistent heuristics (again admissible and consistent)."""

    def __init__(self, parts: Sequence[Heuristic], name: str = "max") -> None:
        self.parts = list(parts)
        self.name = name
        self.dynamic = any(p.dynamic for p in self.parts)

    def state_bound(self, v: int, x: int, z: int) -> float:
        """The largest of the parts' state bounds."""
        return max(p.state_bound(v, x, z) for p in self.parts)

    def quick_bound(self, v: int, x: int, z: int) -> float:
        """The largest of the parts' quick bounds."""
        return max(p.quick_bound(v, x, z) for p in self.parts)

    def pending_bound(self, v: int, x: int, z: int, edge: Edge) -> float:
        """The largest of the parts' pending bounds."""
        return max(p.pending_bound(v, x, z, edge) for p in self.parts)


class PreparedHeuristic(NamedTuple):
    """What :func:`make_heuristic` built: the bound, and how its certain labels were prepared."""

    heuristic: Heuristic
    certain_skipped: bool  # the up-front certain labels were skipped (more edges than certain_edge_limit)
    certain_labels: int  # edges whose certain label was prepared up front


def make_heuristic(
    name: str,
    risk: RiskTable,
    cache: CacheView,
    relevant_out: Sequence[Sequence[int]],
    goals: set[int],
    label_of: Callable[[Edge], int],
    *,
    charge_displaced: bool,
    certain_edge_limit: int | None,
    frontier_cap: int,
    mcr_label_limit: int | None,
) -> PreparedHeuristic:
    """The bound ``name`` (one of HEURISTICS) of a search over ``relevant_out`` (the goal-reachable
    out-edges of every vertex) toward ``goals``. ``label_of(e)`` is the model's certain label of edge e;
    the certain bounds ("certain", "max", "combined") label every relevant edge here, in vertex order,
    unless there are more than ``certain_edge_limit``: then "certain" becomes the per-edge lazy
    :class:`EdgeCertainHeuristic` and "max" / "combined" use empty labels. ``charge_displaced``: the
    search charges A_e | B_e (cost mode "full"; "combined" then charges both too). The cache-reading
    bounds are registered as ``cache`` listeners."""
    if name == "zero":
        return PreparedHeuristic(ZeroHeuristic(risk), False, 0)
    certain = None
    skipped, labelled = False, 0
    if name in ("certain", "max", "combined"):
        labels = {}
        n_edges = sum(len(ws) for ws in relevant_out)
        if certain_edge_limit is not None and n_edges > certain_edge_limit:
            skipped = True
            if name == "certain":
                return PreparedHeuristic(EdgeCertainHeuristic(label_of, risk), True, 0)
        for u, ws in enumerate(relevant_out if not skipped else ()):
            for w in ws:
                lab = label_of((u, w))
                if lab:
                    labels[(u, w)] = lab
        labelled = 0 if skipped else n_edges
        certain = CertainHeuristic(relevant_out, goals, labels, risk, frontier_cap)
        if name == "certain":
            return PreparedHeuristic(certain, skipped, labelled)
    if name == "combined":
        h = HMCRHeuristic(
            cache,
            relevant_out,
            goals,
            risk,
            charge="displaced" if charge_displaced else "direct",
            suffix=certain,
            name="combined",
            label_limit=mcr_label_limit,
        )
    else:
        h = HMCRHeuristic(cache, relevant_out, goals, risk, charge="direct", label_limit=mcr_label_limit)
    cache.listeners.append(h.on_cached)
    if name != "max":
        return PreparedHeuristic(h, skipped, labelled)
    if certain is None:  # cannot happen: "max" prepared its certain part above
        raise ConfigError("heuristic 'max' needs its certain part")
    return PreparedHeuristic(MaxHeuristic([h, certain]), skipped, labelled)
