"""Soundness of the physics-free answers against full rollouts, on random short edges among and above
the objects of a cluttered 10-object tabletop: the contact-free shortcut never calls an edge free
that displaces something, and every certain-displacement label is displaced in the rollout."""

import pytest

from casco_robot.objectsets import bits
from casco_robot.scenarios import tabletop
from experiments.bench_rollouts import random_edges
from planning.rollout import MujocoTransitionModel, RolloutOptions


def check_soundness(seed: int, n_edges: int) -> dict:
    scene = tabletop(seed=seed, n_objects=10)
    V, edges = random_edges(scene, n_vertices=120, n_edges=n_edges, seed=seed)
    x0 = scene.arrangement()
    with MujocoTransitionModel(scene, V, RolloutOptions(shortcut=False, workers=2)) as tm:
        free = [tm.contact_free(x0, e) for e in edges]
        certain = [tm.certain_direct(e) for e in edges]
        results = tm.simulate_batch([(x0, e) for e in edges])
        # second edges from the arrangements the first ones produced (objects toppled, shifted), robot
        # continuing from where the first edge ended
        follow = []
        for e, r in zip(edges, results):
            if r.ok and r.displaced:
                follow += [(r.arrangement, e2) for e2 in edges if e2[0] == e[1]][:3]
        free2 = [tm.contact_free(x, e2) for x, e2 in follow]
        results2 = tm.simulate_batch(follow)
        stats = tm.stats
    unsound_free2 = [
        (x, e2)
        for (x, e2), f, r in zip(follow, free2, results2)
        if f and not (r.ok and r.displaced == 0 and r.arrangement.key == x.key)
    ]
    unsound_free = [
        (e, r)
        for e, f, r in zip(edges, free, results)
        if f and not (r.ok and r.displaced == 0 and r.arrangement.key == x0.key)
    ]
    labels = [(e, i, r) for e, c, r in zip(edges, certain, results) for i in bits(c)]
    unsound_labels = [(e, i, r) for e, i, r in labels if r.ok and not (r.displaced >> i) & 1]
    touched = sum(r.ok and r.displaced != 0 for r in results) + sum(not r.ok for r in results)
    return {
        "edges": len(edges),
        "free": sum(free),
        "unsound_free": unsound_free,
        "labels": len(labels),
        "second_edges": len(follow),
        "second_free": sum(free2),
        "unsound_second_free": unsound_free2,
        "labels_on_success": sum(r.ok for _, _, r in labels),
        "unsound_labels": unsound_labels,
        "touching_edges": touched,
        "max_free_deviation": stats.max_free_deviation,
        "max_penetration": stats.max_penetration,
        "failures": stats.failures,
    }


def assert_sound(out: dict, free_deviation_bound: float = RolloutOptions().free_deviation):
    print(out | {k: len(out[k]) for k in ("unsound_free", "unsound_labels", "unsound_second_free")})
    assert out["unsound_free"] == [] and out["unsound_second_free"] == []
    assert out["unsound_labels"] == []
    # the sample is not trivial: the shortcut serves some edges, many edges touch objects
    assert 0.1 * out["edges"] < out["free"] < 0.9 * out["edges"]
    assert out["touching_edges"] > 0.3 * out["edges"]
    assert out["max_free_deviation"] < free_deviation_bound  # the premise of the shortcut's margin
    # Hard impacts the sustained-deviation criterion forgives can press past the certain labels' slack;
    # the rollout then re-checks the labels itself (blocked if one slipped past), so the labels stay
    # sound (asserted above). Hits at 250-450 N press up to 16 mm into an object (500 edges, seed 1);
    # the contact model must still keep the arm from passing through one: less than the thinnest
    # category's half size (sponge, 2 cm).
    assert out["max_penetration"] < 0.02


def test_shortcut_and_certain_labels_sound_on_random_edges_smoke():
    assert_sound(check_soundness(seed=0, n_edges=150))


@pytest.mark.slow
def test_shortcut_and_certain_labels_sound_on_500_random_edges():
    out = check_soundness(seed=1, n_edges=500)
    assert_sound(out)
    assert out["labels"] > 0
