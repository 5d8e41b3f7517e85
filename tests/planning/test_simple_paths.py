"""The simple-path bookkeeping's reachable sets: the component labelling agrees with graph search."""

import random

from planning.simple_paths import SimplePathLabels, _Components, reach_by_search


def _random_case(rng: random.Random, directed: bool):
    n = rng.randint(2, 60)
    adj = [set() for _ in range(n)]
    for _ in range(rng.randint(0, 3 * n)):
        a, b = rng.randrange(n), rng.randrange(n)
        if a != b:
            adj[a].add(b)
            if not directed:
                adj[b].add(a)
    goals = set(rng.sample(range(n), rng.randint(1, min(3, n))))
    relevant_out = [() if u in goals else tuple(sorted(adj[u])) for u in range(n)]
    return n, relevant_out, sum(1 << g for g in goals)


def test_component_reach_equals_graph_search_on_symmetric_graphs():
    rng = random.Random(7)
    checked = 0
    for _ in range(300):
        n, rel, goal_mask = _random_case(rng, directed=False)
        comp = _Components.of(rel, goal_mask)
        assert comp is not None
        for _ in range(20):
            w = rng.randrange(n)
            allowed = rng.getrandbits(n) & ~(1 << w)
            assert comp.reach(w, allowed) == reach_by_search(rel, w, allowed)
            checked += comp.reach(w, allowed) != 0
    assert checked > 1000  # mostly non-trivial sets


def test_directed_graphs_fall_back_to_graph_search():
    rng = random.Random(3)
    fell_back = 0
    for _ in range(100):
        n, rel, goal_mask = _random_case(rng, directed=True)
        labels = SimplePathLabels(rel, goal_mask)
        fell_back += labels._components is None
        for _ in range(10):
            w = rng.randrange(n)
            allowed = rng.getrandbits(n) & ~(1 << w)
            assert labels.reach(w, allowed) == reach_by_search(rel, w, allowed)
    assert fell_back > 50
