"""The transition cache of a CaSCo search: every answered (arrangement, directed edge), failures too.

Within a search no transition is simulated twice: outcomes are kept per (arrangement id, edge)
with the successor arrangement interned (``Arrangements``: one id per arrangement key), and the
cache counts, per node (u, X), how many of u's goal-reachable out-edges it holds, so the
cache-reading heuristics know which nodes still have an unsimulated exit and are told when an
edge is cached (``listeners``). A replan is a new search with a new cache.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from casco_robot.scene import Arrangement


class Outcome:
    """A cached transition with the successor arrangement interned."""

    __slots__ = ("next_x", "direct", "cascade", "failure", "simulated")

    def __init__(self, next_x: int, direct: int, cascade: int, failure: str | None, simulated: bool) -> None:
        self.next_x = next_x
        self.direct = direct
        self.cascade = cascade
        self.failure = failure
        self.simulated = simulated


class TransitionCache:
    """Simulated outcomes keyed by (arrangement id, directed edge); failures are cached too.

    Tracks, per node (u, X), how many of u's goal-reachable out-edges are cached, so the
    cache-reading heuristics know which nodes are still open (have an unsimulated exit).
    """

    def __init__(self, relevant_out: Sequence[Sequence[int]]) -> None:
        self.relevant_out = relevant_out
        self.table: dict[tuple[int, int, int], Outcome] = {}
        self._count: dict[tuple[int, int], int] = {}
        self.listeners: list[Callable[[int, int, bool], None]] = []

    def get(self, x: int, u: int, w: int) -> Outcome | None:
        """The cached outcome of edge (u, w) from arrangement id x, or None."""
        return self.table.get((x, u, w))

    def outcome(self, x: int, u: int, w: int) -> Outcome:
        """The cached outcome of edge (u, w) from arrangement id x, which must be cached."""
        return self.table[(x, u, w)]

    def is_open(self, u: int, x: int) -> bool:
        """True while some goal-reachable out-edge of u is not cached at arrangement id x."""
        return self._count.get((u, x), 0) < len(self.relevant_out[u])

    def put(self, x: int, u: int, w: int, outcome: Outcome) -> None:
        """Cache an outcome and tell the listeners (the cache-reading heuristics)."""
        self.table[(x, u, w)] = outcome
        n = self._count.get((u, x), 0) + 1
        self._count[(u, x)] = n
        closed = n >= len(self.relevant_out[u])
        for listener in self.listeners:
            listener(u, x, closed)


class Arrangements:
    """Interning: one id per arrangement key."""

    def __init__(self) -> None:
        self.items: list[Arrangement] = []
        self.ids: dict[bytes, int] = {}

    def intern(self, arrangement: Arrangement) -> int:
        i = self.ids.get(arrangement.key)
        if i is None:
            i = len(self.items)
            self.ids[arrangement.key] = i
            self.items.append(arrangement)
        return i
