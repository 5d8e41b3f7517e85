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

Label = tuple[int, float]  # (reachable mask C, route length g)


class SimplePathLabels:
    """Reachable sets C (memoized) and the non-dominated labels (C, g) per (v, X, Z)."""

    def __init__(self, relevant_out: Sequence[Sequence[int]], goal_mask: int):
        self.relevant_out = relevant_out
        self.goal_mask = goal_mask
        self._reach_memo: dict[tuple[int, int], int] = {}
        self.labels: dict[tuple[int, int, int], list[Label]] = {}

    def reach(self, w: int, allowed: int) -> int:
        """C: the vertices of ``allowed`` reachable from w by simple continuations (goals end routes,
        so they are reached but not passed through)."""
        key = (w, allowed)
        c = self._reach_memo.get(key)
        if c is None:
            c, stack = 0, [w]
            out = self.relevant_out
            while stack:
                u = stack.pop()
                for y in out[u]:
                    bit = 1 << y
                    if allowed & bit and not c & bit:
                        c |= bit
                        stack.append(y)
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
