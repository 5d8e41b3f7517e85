"""The open list of the CaSCo search: one heap of state entries and pending entries.

An entry is ordered by (key, length_key, tiebreak). ``key`` is the entry's lower bound on the
final objective (risk bound F plus lambda times the length key), ``length_key`` the route
length bound that breaks ties between equal risks, and ``tiebreak`` is minus the push counter,
unique per entry, so the order never reaches the other fields and among equal keys the newest
entry comes first (depth first: a goal, hence an upper bound, is reached sooner).
"""

from __future__ import annotations

import heapq
from typing import NamedTuple

State = tuple[int, int, int, int]  # (vertex, interned arrangement id, paid mask, reachable mask C)
Edge = tuple[int, int]


class OpenEntry(NamedTuple):
    """A state entry (v, X, Z, C) reached through simulated transitions, or a pending entry: an
    out-edge of an expanded state whose outcome from X is not cached yet (its key is the edge's
    lower bound; it has no successor until simulated)."""

    key: float  # risk bound + lambda * length_key
    length_key: float  # route length so far + edge length (pending) + length heuristic
    tiebreak: int  # minus the push counter
    pending: bool
    state: State  # the state, or the expanded state the pending edge leaves
    g: float  # route length to ``state``
    edge: Edge | None  # the unsimulated edge (pending entries only)
    risk_bound: float  # F: lower bound on the final paid risk, as pushed

    @property
    def pending_edge(self) -> Edge:
        """The unsimulated edge of a pending entry (a state entry has none)."""
        if self.edge is None:
            raise ValueError(f"state entry {self.state} has no pending edge")
        return self.edge


class OpenList:
    """A binary heap of :class:`OpenEntry`; ``push`` numbers the entries for the tie-break."""

    def __init__(self) -> None:
        self._heap: list[OpenEntry] = []
        self._counter = 0

    def __bool__(self) -> bool:
        return bool(self._heap)

    def push(
        self, key: float, length_key: float, pending: bool, state: State, g: float, edge: Edge | None, risk_bound: float
    ) -> None:
        """Add a new entry (it becomes the newest among equal keys)."""
        self._counter += 1
        heapq.heappush(self._heap, OpenEntry(key, length_key, -self._counter, pending, state, g, edge, risk_bound))

    def pop(self) -> OpenEntry:
        """Remove and return the entry with the smallest (key, length_key, tiebreak)."""
        return heapq.heappop(self._heap)

    def put_back(self, entry: OpenEntry) -> None:
        """Return a popped entry unchanged (its tie-break number included)."""
        heapq.heappush(self._heap, entry)

    def smallest(self, k: int) -> list[OpenEntry]:
        """The ``k`` best entries in order, without removing them: in a binary heap they all lie in its
        first 2**k - 1 slots, so the scan does not grow with the open list."""
        return heapq.nsmallest(k, self._heap[: (1 << k) - 1])

    def clear(self) -> None:
        """Drop every entry (the search has proved that none can improve the incumbent)."""
        self._heap.clear()
