"""Batching look-ahead of the CaSCo search (``SearchOptions.batch_size > 1``).

When the best open entry is a pending transition, the search may simulate several pending
transitions in one ``model.simulate_batch`` call. The extra ones are the next best pending
entries of the open list; with a cache-free heuristic the look-ahead also works ahead in key
order (expanding states, answering cached transitions) to find them, exactly as the main loop
would have processed those entries. Optimality does not change: every entry below the upper
bound is still processed, entries that cannot be handled now go back unchanged, and a state
reached more cheaply later is re-expanded. Entries the model answers without physics (its
contact-free shortcut) are answered on the spot, so a batch holds physics rollouts only.
"""

from __future__ import annotations

from typing import Protocol

from planning.heuristics import Heuristic
from planning.openlist import OpenEntry, OpenList, State
from planning.search_options import SearchStats
from planning.transition import Edge, Transition, TransitionModel
from planning.transition_cache import Arrangements, Outcome, TransitionCache


class RunningSearch(Protocol):
    """What the look-ahead reads and calls of the running search (``planning.search._Search``): its
    open list, costs, caches and the expand / generate / answer steps of Algorithm 1."""

    model: TransitionModel
    open: OpenList
    best_g: dict[State, float]
    expanded: dict[State, float]
    h: Heuristic
    stats: SearchStats
    cache: TransitionCache
    arr: Arrangements

    def _answer(self, ent: OpenEntry, tr: Transition) -> None: ...

    def _beyond_ub(self, k0: float, k1: float) -> bool: ...

    def _expand(self, s: State, g: float) -> None: ...

    def _generate(self, s: State, g: float, e: Edge, out: Outcome, pending_bound: float | None = None) -> None: ...


INF = float("inf")


class BatchLookahead:
    """Collects the batch of pending entries that start with ``first``; ``search`` is the running
    search (its open list, caches and the expand / generate / answer steps of Algorithm 1)."""

    def __init__(self, search: RunningSearch, batch_size: int) -> None:
        self.search = search
        self.batch_size = batch_size
        self.max_pops = 8 * batch_size  # look no further ahead than this many entries
        self.answer = getattr(search.model, "shortcut_answer", None)

    def collect(self, first: OpenEntry) -> list[OpenEntry]:
        """The pending entries to simulate together, ``first`` first; empty when the model answered
        ``first`` without physics (it is then already recorded and its successor generated)."""
        s = self.search
        if self.answer is not None:
            tr = self.answer(s.arr.items[first.state[1]], first.pending_edge)
            if tr is not None:
                s._answer(first, tr)
                return []
        batch = [first]
        seen = {(first.state[1], first.pending_edge)}
        put_back: list[OpenEntry] = []
        pops = 0
        while len(batch) < self.batch_size and s.open and pops < self.max_pops:
            nxt = s.open.pop()
            pops += 1
            if s._beyond_ub(nxt.key, nxt.length_key):
                put_back.append(nxt)
                break
            if nxt.g > s.best_g[nxt.state]:
                continue  # stale: the main loop would drop it too
            if nxt.pending:
                self._take_pending(nxt, batch, seen, put_back)
            elif not s.h.dynamic:
                # Work ahead: expand the state now, in key order as the main loop would, so that
                # its pending edges can join this batch.
                s.stats.iterations += 1
                if s.expanded.get(nxt.state, INF) > nxt.g:
                    s.expanded[nxt.state] = nxt.g
                    s._expand(nxt.state, nxt.g)
            else:
                put_back.append(nxt)  # a growing bound must be re-evaluated by the main loop
        for ent in put_back:
            s.open.put_back(ent)
        return batch

    def _take_pending(self, ent: OpenEntry, batch: list[OpenEntry], seen: set, put_back: list[OpenEntry]) -> None:
        s = self.search
        x, e = ent.state[1], ent.pending_edge
        out = s.cache.get(x, e[0], e[1])
        if out is None and (x, e) not in seen:
            tr = self.answer(s.arr.items[x], e) if self.answer is not None else None
            if tr is not None:
                s.stats.iterations += 1
                s._answer(ent, tr)
                return
            batch.append(ent)
            seen.add((x, e))
        elif out is not None and not s.h.dynamic:
            s.stats.iterations += 1
            s.stats.cache_hits += 1
            if out.failure is None:
                s._generate(ent.state, ent.g, e, out, ent.risk_bound)
        else:
            put_back.append(ent)
