"""The K diversified start-goal routes of the roadmap (planning/roadmap.py, step 4 of ``build_roadmap``).

Repeated Dijkstra with multiplicative penalties: after each route the weights of its edges grow by
``route_penalty`` and, with the vertices' TCP positions, every edge touching a vertex near the
route's TCP path by ``corridor_penalty``, so later routes take other edges and other workspace
corridors (docs/design.md, "Route choice"; why K = 30: docs/measurements.md#routes-k--30).
"""

from __future__ import annotations

import numpy as np


def diversified_routes(
    n: int,
    edges: np.ndarray,
    weights: np.ndarray,
    start: int,
    goals: np.ndarray,
    k: int,
    penalty: float,
    max_attempts: int,
    tcp: np.ndarray | None = None,
    corridor_penalty: float = 1.0,
    corridor_radius: float = 0.0,
) -> list[list[int]]:
    """Up to ``k`` start-goal vertex lists with pairwise distinct sequences (Dijkstra with multiplicative penalties).

    After each route its edges' weights are multiplied by ``penalty``; with ``tcp`` (n,3 TCP
    positions of the vertices) and ``corridor_penalty`` > 1, every edge touching a vertex within
    ``corridor_radius`` of the route's TCP points (its own vertices included, start and goals
    excluded: every route shares those) is multiplied by ``corridor_penalty`` too, so later
    routes avoid the vertices and the workspace corridor of earlier ones, not only their edges."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    corridor_tcp = tcp if corridor_penalty > 1.0 else None
    if corridor_tcp is not None:
        from scipy.spatial import cKDTree

        tree = cKDTree(corridor_tcp)
        terminal = np.zeros(n, bool)
        terminal[start] = True
        terminal[np.asarray(goals, int)] = True
    w = weights.astype(float).copy()
    eid = {(int(a), int(b)): i for i, (a, b) in enumerate(edges)}
    routes: list[list[int]] = []
    seen: set[tuple[int, ...]] = set()
    for _ in range(max_attempts):
        if len(routes) >= k:
            break
        g = coo_matrix(
            (np.r_[w, w], (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])), shape=(n, n)
        ).tocsr()
        dist, pred = dijkstra(g, directed=True, indices=start, return_predecessors=True)
        gd = dist[goals]
        if not np.isfinite(gd).any():
            break
        v = int(goals[int(np.argmin(gd))])
        path = [v]
        while v != start:
            v = int(pred[v])
            path.append(v)
        path.reverse()
        ids = [eid[(min(a, b), max(a, b))] for a, b in zip(path[:-1], path[1:])]
        w[ids] *= penalty
        if corridor_tcp is not None:
            near = np.zeros(n, bool)
            near[path] = True
            if corridor_radius > 0:
                for hits in tree.query_ball_point(corridor_tcp[path], corridor_radius):
                    near[hits] = True
            near &= ~terminal
            w[near[edges[:, 0]] | near[edges[:, 1]]] *= corridor_penalty
        if tuple(path) not in seen:  # a repeat is dropped; its edges were penalised again, so the next run differs
            seen.add(tuple(path))
            routes.append(path)
    return routes
