"""The roadmap as the search sees it: vertices 0..n-1, adjacency lists, optional edge lengths.

Kept minimal on purpose so any roadmap builder (PRM in joint space, a union of diversified
routes, a synthetic test graph) can hand its graph to the search without conversion. An
undirected roadmap lists each edge in both vertices' adjacency; the search uses directed
edges (u, w) for every w in ``neighbors[u]`` because outcomes depend on the direction.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from casco_robot.errors import CascoError


class SearchInputError(CascoError, ValueError):
    """An input of the search (graph, start, goal, risks, arrangement, options) is invalid."""


@dataclass(frozen=True, eq=False)
class RoadmapGraph:
    """Adjacency of the roadmap.

    Fields:
        neighbors: ``neighbors[u]`` lists the vertices reachable from ``u`` by one edge.
        edge_length: optional ``edge_length(u, w) -> float >= 0`` (e.g. joint-space length);
            used as the secondary objective / tie-break. When None every edge has length 1
            (ties are then broken toward fewer edges).
    """

    neighbors: tuple[tuple[int, ...], ...]
    edge_length: Callable[[int, int], float] | None = None

    @staticmethod
    def of(
        graph: RoadmapGraph | Sequence[Sequence[int]], edge_length: Callable[[int, int], float] | None = None
    ) -> RoadmapGraph:
        """Validate and normalize a graph given as a RoadmapGraph or plain adjacency lists."""
        neighbors: Sequence[Sequence[int]]
        if isinstance(graph, RoadmapGraph):
            neighbors, length = graph.neighbors, graph.edge_length if edge_length is None else edge_length
        else:
            neighbors, length = graph, edge_length
        try:
            adj = tuple(tuple(int(w) for w in ws) for ws in neighbors)
        except (TypeError, ValueError) as exc:
            raise SearchInputError(f"graph neighbors must be a sequence of integer sequences: {exc}") from None
        n = len(adj)
        if n == 0:
            raise SearchInputError("graph has no vertices")
        for u, ws in enumerate(adj):
            for w in ws:
                if not 0 <= w < n:
                    raise SearchInputError(f"graph neighbors[{u}] contains {w}, valid vertices are 0..{n - 1}")
                if w == u:
                    raise SearchInputError(f"graph neighbors[{u}] contains a self-loop")
            if len(set(ws)) != len(ws):
                raise SearchInputError(f"graph neighbors[{u}] lists a vertex twice: {list(ws)}")
        return RoadmapGraph(adj, length)

    @property
    def num_vertices(self) -> int:
        """Number of vertices."""
        return len(self.neighbors)

    def edges(self) -> Iterable[tuple[int, int]]:
        """Every directed edge (u, w)."""
        for u, ws in enumerate(self.neighbors):
            for w in ws:
                yield (u, w)

    def length(self, u: int, w: int) -> float:
        """Length of edge (u, w) (1 without an ``edge_length``); SearchInputError if not finite and >= 0."""
        if self.edge_length is None:
            return 1.0
        value = float(self.edge_length(u, w))
        if not value >= 0.0 or value == float("inf"):
            raise SearchInputError(f"edge_length({u}, {w}) = {value}; lengths must be finite and >= 0")
        return value

    def predecessors(self) -> list[list[int]]:
        """Reverse adjacency lists: ``pred[w]`` = every u with an edge (u, w)."""
        pred: list[list[int]] = [[] for _ in self.neighbors]
        for u, ws in enumerate(self.neighbors):
            for w in ws:
                pred[w].append(u)
        return pred

    def distance_to(self, goals: Iterable[int]) -> list[float]:
        """Shortest edge-length distance from every vertex to the nearest goal (inf if none reachable)."""
        dist = [float("inf")] * self.num_vertices
        pred = self.predecessors()
        heap = []
        for g in goals:
            dist[g] = 0.0
            heap.append((0.0, g))
        heapq.heapify(heap)
        while heap:
            d, w = heapq.heappop(heap)
            if d > dist[w]:
                continue
            for u in pred[w]:
                nd = d + self.length(u, w)
                if nd < dist[u]:
                    dist[u] = nd
                    heapq.heappush(heap, (nd, u))
        return dist
