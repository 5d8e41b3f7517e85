"""Simple-path bookkeeping of the CaSCo search (``SearchOptions.simple_paths``).

A route may not revisit a roadmap vertex, so a state carries C, the set of vertices reachable
from its vertex without revisiting (goals end routes: they are reached, not passed through).
The completions of a state are exactly the simple paths from v inside C, so C replaces the
visited set without loss. Two exact reductions follow (see planning/search.py):

- a successor w whose C' = reach(w, C - {w}) holds no goal is a dead end;
- a label (C1, g1) at (v, X, Z) dominates (C2, g2) when C1 is a superset of C2 and g1 <= g2.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

Label = tuple[int, float]  # (reachable mask C, route length g)


class SimplePathLabels:
    """Reachable sets C (memoized) and the non-dominated labels (C, g) per (v, X, Z)."""

    def __init__(self, relevant_out: Sequence[Sequence[int]], goal_mask: int) -> None:
        self.relevant_out = relevant_out
        self.goal_mask = goal_mask
        self._reach_memo: dict[tuple[int, int], int] = {}
        self.labels: dict[tuple[int, int, int], list[Label]] = {}
        self._components = _Components.of(relevant_out, goal_mask)

    def reach(self, w: int, allowed: int) -> int:
        """C: the vertices of ``allowed`` reachable from w by simple continuations (goals end routes,
        so they are reached but not passed through); w itself must not be in ``allowed``."""
        key = (w, allowed)
        c = self._reach_memo.get(key)
        if c is None:
            if self._components is not None:
                c = self._components.reach(w, allowed)
            else:
                c = reach_by_search(self.relevant_out, w, allowed)
            self._reach_memo[key] = c
        return c

    def may_enter(self, w: int, c: int) -> bool:
        """w is unvisited and a goal is still reachable from it without revisiting."""
        if not c >> w & 1:
            return False
        return bool(self.goal_mask >> w & 1) or bool(self.reach(w, c & ~(1 << w)) & self.goal_mask)

    def successor_reach(self, w: int, c: int) -> int:
        """C of the state entered at w from a state whose reachable set is c."""
        return self.reach(w, c & ~(1 << w))

    def insert(self, key: tuple[int, int, int], c2: int, g2: float) -> list[int] | None:
        """Add the label (c2, g2) at ``key`` = (v, X, Z). None when an existing label dominates it
        (the state is dropped, exactly); otherwise the reachable sets of the labels it retires,
        whose open entries the search must treat as stale."""
        family = self.labels.get(key)
        if family is None:
            self.labels[key] = [(c2, g2)]
            return []
        for c, g in family:
            if c2 & ~c == 0 and g <= g2:
                return None
        keep, retired = [], []
        for c, g in family:
            if c & ~c2 == 0 and g2 <= g:
                retired.append(c)
            else:
                keep.append((c, g))
        keep.append((c2, g2))
        self.labels[key] = keep
        return retired


def reach_by_search(relevant_out: Sequence[Sequence[int]], w: int, allowed: int) -> int:
    """The reachable set by graph search on bitmasks (any directed graph; the reference of _Components)."""
    c, stack = 0, [w]
    while stack:
        u = stack.pop()
        for y in relevant_out[u]:
            bit = 1 << y
            if allowed & bit and not c & bit:
                c |= bit
                stack.append(y)
    return c


class _Components:
    """Reachable sets of a symmetric graph from connected components (one labelling per allowed set).

    When every edge between two non-goal vertices has its reverse (a roadmap), what w reaches
    through ``allowed`` is its connected component among the non-goal vertices of allowed + {w},
    minus w, plus the goals of ``allowed`` adjacent to that component. All neighbours of an expanded
    state share the same allowed + {w} = C, so one compiled labelling answers all of them, far cheaper
    than a bitmask search per neighbour (see docs/measurements.md#simple-path-labelling).
    """

    def __init__(
        self, n: int, src: np.ndarray, dst: np.ndarray, goal_src: np.ndarray, goal_dst: np.ndarray, goal_mask: int
    ) -> None:
        self.n = n
        self.nbytes = (n + 7) // 8
        self.src, self.dst = src, dst
        self.goal_src, self.goal_dst = goal_src, goal_dst
        self.goal_mask = goal_mask
        self.not_goal = ~self.bits(goal_mask)
        self._labels: dict[int, np.ndarray] = {}

    @staticmethod
    def of(relevant_out: Sequence[Sequence[int]], goal_mask: int) -> _Components | None:
        """The component labelling of ``relevant_out``, or None if some non-goal edge has no reverse."""
        edges, goal_edges = set(), []
        for u, ws in enumerate(relevant_out):
            if goal_mask >> u & 1:
                continue
            for y in ws:
                if goal_mask >> y & 1:
                    goal_edges.append((u, y))
                else:
                    edges.add((u, y))
        if any((y, u) not in edges for u, y in edges):
            return None
        e = np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
        ge = np.array(goal_edges, dtype=np.int64).reshape(-1, 2)
        return _Components(len(relevant_out), e[:, 0], e[:, 1], ge[:, 0], ge[:, 1], goal_mask)

    def bits(self, mask: int) -> np.ndarray:
        """A vertex bitmask as a boolean array."""
        raw = np.frombuffer(mask.to_bytes(self.nbytes, "little"), dtype=np.uint8)
        return np.unpackbits(raw, bitorder="little")[: self.n].astype(bool)

    def mask(self, members: np.ndarray) -> int:
        """A boolean array as a vertex bitmask."""
        return int.from_bytes(np.packbits(members, bitorder="little").tobytes(), "little")

    def labelling(self, passable: int) -> np.ndarray:
        """Component label of every vertex in the subgraph induced by the passable (non-goal) vertices."""
        lab = self._labels.get(passable)
        if lab is None:
            inside = self.bits(passable)
            keep = inside[self.src] & inside[self.dst]
            rows = self.src[keep]
            indptr = np.zeros(self.n + 1, dtype=np.int64)
            np.cumsum(np.bincount(rows, minlength=self.n), out=indptr[1:])
            graph = csr_matrix((np.ones(len(rows), dtype=np.int8), self.dst[keep], indptr), shape=(self.n, self.n))
            lab = connected_components(graph, directed=False)[1]
            if len(self._labels) >= 64:  # the expansions of one C are consecutive: a small memo suffices
                self._labels.pop(next(iter(self._labels)))
            self._labels[passable] = lab
        return lab

    def reach(self, w: int, allowed: int) -> int:
        """What reach_by_search(relevant_out, w, allowed) returns, for w not in ``allowed``."""
        if not self.not_goal[w]:
            return 0  # goals end routes
        passable = (allowed | 1 << w) & ~self.goal_mask
        lab = self.labelling(passable)
        comp = lab == lab[w]  # vertices outside passable are singletons of their own
        hit = comp[self.goal_src]
        goals = 0
        for g in np.unique(self.goal_dst[hit]).tolist():
            if allowed >> g & 1:
                goals |= 1 << g
        comp[w] = False
        return self.mask(comp) | goals
