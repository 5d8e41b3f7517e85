import itertools

import numpy as np

from casco_robot.objectsets import pay_once_risk
from planning.static_mcr import shortest_path, solve_mcr


def _random_instance(rng):
    n = int(rng.integers(5, 9))
    pts = rng.uniform(0, 1, (n, 2))
    nbr = [[] for _ in range(n)]
    for a, b in itertools.combinations(range(n), 2):
        if rng.uniform() < 0.45:
            nbr[a].append(b)
            nbr[b].append(a)
    m = int(rng.integers(2, 6))
    labels = {}
    for a in range(n):
        for b in nbr[a]:
            if (b, a) in labels:
                labels[(a, b)] = labels[(b, a)]
            else:
                labels[(a, b)] = int(rng.integers(0, 1 << m)) if rng.uniform() < 0.6 else 0
    w = rng.integers(0, 4, m).astype(float)
    length = lambda u, v: float(np.linalg.norm(pts[u] - pts[v]))  # noqa: E731
    return n, nbr, labels, w, length


def _simple_paths(nbr, s, g):
    stack = [(s, [s])]
    while stack:
        v, p = stack.pop()
        if v == g:
            yield p
            continue
        for w in nbr[v]:
            if w not in p:
                stack.append((w, p + [w]))


def test_mcr_matches_brute_force_on_200_random_graphs():
    rng = np.random.default_rng(5)
    for _ in range(200):
        n, nbr, labels, w, length = _random_instance(rng)
        res = solve_mcr(nbr, lambda u, v: labels[(u, v)], w, 0, {n - 1}, length)  # noqa: B023
        best = None
        for p in _simple_paths(nbr, 0, n - 1):
            mask = 0
            for u, v in zip(p, p[1:]):
                mask |= labels[(u, v)]
            key = (pay_once_risk(mask, w), sum(length(u, v) for u, v in zip(p, p[1:])))
            best = key if best is None or key < best else best
        if best is None:
            assert res.path is None
            continue
        assert res.cost == best[0]
        assert abs(res.length - best[1]) < 1e-9
        # the returned path really has that cost
        mask = 0
        for u, v in zip(res.path, res.path[1:]):
            assert v in nbr[u]
            mask |= labels[(u, v)]
        assert pay_once_risk(mask, w) == res.cost


def test_shortest_path_with_blocked_edges():
    nbr = [[1, 2], [0, 3], [0, 3], [1, 2]]
    L = {(0, 1): 1.0, (1, 3): 1.0, (0, 2): 1.5, (2, 3): 1.5}
    length = lambda u, v: L.get((u, v), L.get((v, u)))  # noqa: E731
    assert shortest_path(nbr, 0, {3}, length) == ([0, 1, 3], 2.0)
    assert shortest_path(nbr, 0, {3}, length, blocked=lambda u, v: {u, v} == {1, 3}) == ([0, 2, 3], 3.0)
    assert shortest_path(nbr, 0, {3}, length, blocked=lambda u, v: True) == (None, float("inf"))


def test_static_baselines_never_use_an_edge_whose_label_holds_the_target_or_a_never_disturb_object():
    """The rule every method plans under: the cheap route 0-1-3 sweeps the goal's target (weight 1) at X0,
    the other 0-2-3 a weight-3 object; Weighted Static MCR and Uniform-MCR must take 0-2-3, and with a
    never-disturb object on 0-2-3 as well there is no route."""
    from types import SimpleNamespace

    from casco_robot.scene import Goal
    from planning.baselines import run_method

    def obj(name, nd=False):
        return SimpleNamespace(name=name, never_disturb=nd)

    def planner(objects):
        scene = SimpleNamespace(objects=objects, goal=Goal.at_object("target", standoff=0.1))
        scene.object_index = lambda n: [o.name for o in objects].index(n)
        nbrs = [np.array([1, 2]), np.array([0, 3]), np.array([0, 3]), np.array([1, 2])]
        roadmap = SimpleNamespace(start=0, goals=np.array([3]), edge_length=lambda u, v: 1.0)
        return SimpleNamespace(
            graph=SimpleNamespace(neighbors=nbrs),
            roadmap=roadmap,
            risks=np.array([1.0, 3.0]),
            scene=scene,
            options=SimpleNamespace(search=None),
        )

    touch = {(0, 1): 0, (1, 3): 0b01, (0, 2): 0, (2, 3): 0b10}

    def labels(u, v):
        return touch[(min(u, v), max(u, v))]

    p = planner([obj("target"), obj("vase")])
    for method in ("weighted_static_mcr", "uniform_mcr"):
        res = run_method(p, method, labels=labels)
        assert res.status == "optimal" and res.path == [0, 2, 3], (method, res.path)
    res = run_method(planner([obj("target"), obj("vase", nd=True)]), "weighted_static_mcr", labels=labels)
    assert res.status == "no path" and res.path == []
