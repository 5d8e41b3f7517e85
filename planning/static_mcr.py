"""Exact (weighted) minimum constraint removal on a graph with static edge labels.

Each directed edge carries a label set (bitmask of objects it is taken to displace); a path's
cost is the total weight of the union of its labels, each object paid once. This is the
static-label relaxation the Uniform-MCR and Weighted Static MCR baselines solve, and the
shape of the problem behind the certain-displacement heuristic.

Label-setting search over (vertex, covered set): labels are popped in order of (cost, length);
a label is dominated at its vertex by a settled one whose set is a subset and whose length is
no longer, which keeps the search exact (the cost is monotone in the set) while pruning most
of the exponential space. Ties in cost are broken by path length.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from casco_robot.objectsets import pay_once_risk


@dataclass
class MCRResult:
    path: list[int] | None  # vertex sequence, None when the goal is unreachable
    cost: float  # weight of the union of labels along the path
    covered: int  # bitmask of the union
    length: float
    labels_expanded: int


def solve_mcr(
    neighbors: Sequence[Sequence[int]],
    edge_label: Callable[[int, int], int],
    weights: np.ndarray,
    start: int,
    goals: set[int] | Sequence[int],
    edge_length: Callable[[int, int], float] | None = None,
    blocked: Callable[[int, int], bool] | None = None,
    max_labels: int = 2_000_000,
) -> MCRResult:
    """Minimum-weight union of labels over start-goal paths (exact), shortest among the minima."""
    goals = set(goals)
    length = edge_length or (lambda u, v: 1.0)
    risks = np.asarray(weights, dtype=float).tolist()  # pay_once_risk reads them as floats
    settled: dict[int, list[tuple[int, float]]] = {}
    heap: list[tuple[float, float, int, int, int]] = [(0.0, 0.0, 0, start, 0)]
    parent: dict[int, tuple[int, int]] = {}  # label id -> (parent label id, vertex)
    next_id = 1
    parent[0] = (-1, start)
    pushed = 0
    while heap:
        cost, dist, lid, v, mask = heapq.heappop(heap)
        labs = settled.setdefault(v, [])
        if any((m & mask) == m and d <= dist + 1e-12 for m, d in labs):
            continue
        labs.append((mask, dist))
        if v in goals:
            path = []
            k = lid
            while k >= 0:
                pk, vk = parent[k]
                path.append(vk)
                k = pk
            return MCRResult(path[::-1], cost, mask, dist, sum(len(x) for x in settled.values()))
        for w in neighbors[v]:
            w = int(w)
            if blocked is not None and blocked(v, w):
                continue
            m2 = mask | edge_label(v, w)
            d2 = dist + length(v, w)
            if any((m & m2) == m and d <= d2 + 1e-12 for m, d in settled.get(w, ())):
                continue
            parent[next_id] = (lid, w)
            heapq.heappush(heap, (pay_once_risk(m2, risks) if m2 != mask else cost, d2, next_id, w, m2))
            next_id += 1
            pushed += 1
            if pushed > max_labels:
                raise RuntimeError(f"MCR label search exceeded {max_labels} labels")
    return MCRResult(None, float("inf"), 0, float("inf"), sum(len(x) for x in settled.values()))


def shortest_path(
    neighbors: Sequence[Sequence[int]],
    start: int,
    goals: set[int] | Sequence[int],
    edge_length: Callable[[int, int], float],
    blocked: Callable[[int, int], bool] | None = None,
) -> tuple[list[int] | None, float]:
    """Dijkstra by edge length, skipping ``blocked`` edges."""
    goals = set(goals)
    dist = {start: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, start)]
    done = set()
    while heap:
        d, v = heapq.heappop(heap)
        if v in done:
            continue
        done.add(v)
        if v in goals:
            path = [v]
            while path[-1] != start:
                path.append(prev[path[-1]])
            return path[::-1], d
        for w in neighbors[v]:
            w = int(w)
            if blocked is not None and blocked(v, w):
                continue
            nd = d + edge_length(v, w)
            if nd < dist.get(w, float("inf")) - 1e-15:
                dist[w] = nd
                prev[w] = v
                heapq.heappush(heap, (nd, w))
    return None, float("inf")
