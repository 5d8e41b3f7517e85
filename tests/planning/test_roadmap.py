"""Roadmap: edges certified free (checked again independently and densely), diverse routes, exact cache round trip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from casco_robot.robot import default_robot
from casco_robot.scenarios import tabletop, tabletop_instance
from planning.collision import CollisionOptions, MujocoStaticChecker, StaticCollisionChecker
from planning.roadmap import (
    Roadmap,
    RoadmapCacheError,
    RoadmapCacheWarning,
    RoadmapError,
    RoadmapParams,
    build_roadmap,
    cache_path,
    clutter_region,
    load_or_build,
    roadmap_key,
)

PARAMS = RoadmapParams(n_nodes=150, k_neighbors=10, n_routes=5, seed=3)


@pytest.fixture(scope="module")
def scene():
    return tabletop(0, 8)


@pytest.fixture(scope="module")
def roadmap(scene):
    return build_roadmap(scene, PARAMS, progress=False)


@pytest.fixture(scope="module")
def reference(scene):
    return MujocoStaticChecker(scene)


def test_nodes_free_and_within_limits(roadmap, reference):
    r = default_robot()
    for q in roadmap.configs:
        assert r.within_limits(q)
        assert reference.is_free(q)


def dense_check(scene, roadmap, reference, n_low: int, n_random: int, step: float = 0.005):
    """Re-check edges with MuJoCo (robot vs statics) and pinocchio (self) every ``step`` m of Cartesian motion.

    The edges whose lowest checked TCP comes closest to the statics are the risky ones: take
    ``n_low`` of those (by midpoint TCP height) plus ``n_random`` random ones.
    """
    checker = StaticCollisionChecker(scene)
    edges = roadmap.edges()
    rng = np.random.default_rng(0)
    mids = 0.5 * (roadmap.configs[edges[:, 0]] + roadmap.configs[edges[:, 1]])
    low = np.argsort(checker.clearance(mids))[:n_low]
    pick = np.unique(np.r_[low, rng.choice(len(edges), n_random, replace=False)])
    for u, v in edges[pick]:
        qa, qb = roadmap.configs[u], roadmap.configs[v]
        n = int(np.ceil(checker.motion_bound(qb - qa)[0] / step)) + 1
        for t in np.linspace(0.0, 1.0, n):
            q = qa + t * (qb - qa)
            assert reference.is_free(q), f"edge ({u}, {v}) collides at t={t:.4f}"
    return len(pick)


def test_sampled_edges_free_under_dense_independent_check(scene, roadmap, reference):
    assert dense_check(scene, roadmap, reference, n_low=20, n_random=15) >= 30


def test_shelf_roadmap_edges_free_and_routes_reach_into_the_shelf():
    from casco_robot.scenarios import shelf_instance

    sc = shelf_instance(0, 6)
    rm = build_roadmap(sc, PARAMS, progress=False)
    assert len(rm.routes) == PARAMS.n_routes
    dense_check(sc, rm, MujocoStaticChecker(sc), n_low=12, n_random=6)


def test_parallel_edge_checking_gives_the_same_roadmap(scene, roadmap, monkeypatch):
    import planning.roadmap as rmod

    monkeypatch.setattr(rmod, "PARALLEL_MIN_EDGES", 1)
    par = build_roadmap(scene, dataclasses.replace(PARAMS, workers=2), progress=False)
    np.testing.assert_array_equal(par.edges(), roadmap.edges())
    assert par.routes == roadmap.routes and par.key == roadmap.key  # the process count is not part of the key


def test_edge_through_obstacle_is_rejected(scene, reference):
    """Pairs of free configurations whose straight segment hits the table (per the reference) are rejected."""
    checker = StaticCollisionChecker(scene)
    rng = np.random.default_rng(1)
    Q = rng.uniform(checker.q_min, checker.q_max, (4000, 2, 7))
    found = 0
    for qa, qb in Q:
        if not (checker.is_free(qa) and checker.is_free(qb)):
            continue
        mid = 0.5 * (qa + qb)
        if reference.static_collision(mid):
            found += 1
            assert not checker.edges_free(qa[None], qb[None])[0]
            if found >= 10:
                break
    assert found >= 3


def test_sphere_model_is_conservative(scene, reference):
    checker = StaticCollisionChecker(scene)
    r = default_robot()
    Q = np.random.default_rng(2).uniform(checker.q_min, checker.q_max, (1500, 7))
    free = checker.config_free(Q)
    for q in Q[free]:
        assert not reference.static_collision(q)
        assert not r.self_collision(q)


def test_motion_bound_covers_sphere_motion(scene):
    checker = StaticCollisionChecker(scene)
    rng = np.random.default_rng(3)
    Q = rng.uniform(checker.q_min, checker.q_max, (300, 7))
    dQ = rng.normal(0, 0.05, Q.shape)
    moved = np.linalg.norm(checker.sphere_centers(Q + dQ) - checker.sphere_centers(Q), axis=-1).max(-1)
    assert np.all(moved <= checker.motion_bound(dQ) + 1e-12)
    # and the bound is not vacuous: within a factor of 20 of the real motion on average
    assert np.median(checker.motion_bound(dQ) / moved) < 20


def test_routes_connect_start_to_goal_and_are_pairwise_distinct(roadmap):
    assert len(roadmap.routes) == PARAMS.n_routes
    assert len({tuple(r) for r in roadmap.routes}) == len(roadmap.routes)
    for r in roadmap.routes:
        assert r[0] == roadmap.start and roadmap.is_goal(r[-1])
        assert all(roadmap.has_edge(a, b) for a, b in zip(r[:-1], r[1:]))
    # the first route is a shortest start-goal path (penalties only come after it)
    assert roadmap.path_length(roadmap.routes[0]) <= min(roadmap.path_length(r) for r in roadmap.routes) + 1e-9


def test_adjacency_is_symmetric_with_true_lengths(roadmap):
    for u, (nb, ln) in enumerate(zip(roadmap.neighbors, roadmap.lengths)):
        assert np.all(np.diff(nb) > 0)
        for v, l in zip(nb, ln):
            assert roadmap.edge_length(int(v), u) == l
            assert l == pytest.approx(np.linalg.norm(roadmap.configs[u] - roadmap.configs[v]))


def test_focused_nodes_have_tcp_in_clutter_region(scene, roadmap):
    checker = StaticCollisionChecker(scene)
    lo, hi = clutter_region(scene, PARAMS)
    p = checker.kin.tcp_poses(roadmap.configs)[:, :3, 3]
    inside = np.all((p >= lo) & (p <= hi), axis=1).mean()
    assert inside >= PARAMS.focus_fraction  # uniform samples alone land there only a few percent of the time


def test_subgraph_is_union_of_routes(roadmap):
    sub = roadmap.subgraph()
    union = set().union(*map(set, roadmap.routes)) | set(
        roadmap.goals.tolist()
    )  # every goal is kept, on a route or not
    assert set(sub.vertex_ids.tolist()) == union
    assert sub.num_edges == len({(min(a, b), max(a, b)) for r in roadmap.routes for a, b in zip(r[:-1], r[1:])})
    for r_sub, r in zip(sub.routes, roadmap.routes):
        assert sub.vertex_ids[r_sub].tolist() == r
    assert sub.vertex_ids[sub.start] == roadmap.start
    np.testing.assert_array_equal(sub.configs, roadmap.configs[sub.vertex_ids])
    induced = roadmap.subgraph(induced=True)
    assert induced.num_edges >= sub.num_edges


def test_save_load_round_trip_is_exact(roadmap, tmp_path):
    path = roadmap.save(tmp_path / "rm.npz")
    back = Roadmap.load(path, expected_key=roadmap.key)
    np.testing.assert_array_equal(back.configs, roadmap.configs)
    assert back.configs.dtype == roadmap.configs.dtype
    for a, b in zip(back.neighbors, roadmap.neighbors):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(back.lengths, roadmap.lengths):
        np.testing.assert_array_equal(a, b)
    assert back.routes == roadmap.routes and back.start == roadmap.start
    np.testing.assert_array_equal(back.goals, roadmap.goals)
    assert back.params == roadmap.params and back.key == roadmap.key


def test_stale_file_is_refused(roadmap, tmp_path):
    path = roadmap.save(tmp_path / "rm.npz")
    with pytest.raises(RoadmapCacheError, match="stale"):
        Roadmap.load(path, expected_key="0" * 64)


def test_stale_cache_file_is_rebuilt_with_warning(scene, roadmap, tmp_path):
    """A file at the cache path of other parameters (say, written by an older build) is not trusted."""
    other = dataclasses.replace(PARAMS, n_routes=3)
    key = roadmap_key(scene, other)
    roadmap.save(cache_path(tmp_path, key))
    with pytest.warns(RoadmapCacheWarning, match="stale"):
        rebuilt = load_or_build(scene, other, cache_dir=tmp_path, progress=False)
    assert rebuilt.key == key and len(rebuilt.routes) == 3
    assert rebuilt.routes == roadmap.routes[:3]  # same roadmap, fewer routes
    assert Roadmap.load(cache_path(tmp_path, key), expected_key=key).routes == rebuilt.routes


def test_corrupted_cache_is_rebuilt_with_warning(scene, roadmap, tmp_path):
    path = roadmap.save(cache_path(tmp_path, roadmap.key))
    data = bytearray(path.read_bytes())
    # flip bytes inside the configs array's payload (the archive stays a readable zip only by chance)
    i = data.find(roadmap.configs[5].tobytes())
    assert i > 0
    data[i : i + 8] = np.float64(1.2345).tobytes()
    path.write_bytes(bytes(data))
    with pytest.raises(RoadmapCacheError):
        Roadmap.load(path)
    with pytest.warns(RoadmapCacheWarning, match="rebuilding"):
        rebuilt = load_or_build(scene, PARAMS, cache_dir=tmp_path, progress=False)
    np.testing.assert_array_equal(rebuilt.configs, roadmap.configs)  # deterministic rebuild
    assert rebuilt.routes == roadmap.routes
    again = Roadmap.load(path, expected_key=roadmap.key)  # the rebuilt file is sound
    assert again.routes == roadmap.routes


def test_truncated_cache_is_rebuilt_with_warning(scene, roadmap, tmp_path):
    path = roadmap.save(cache_path(tmp_path, roadmap.key))
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.warns(RoadmapCacheWarning):
        rebuilt = load_or_build(scene, PARAMS, cache_dir=tmp_path, progress=False)
    assert rebuilt.routes == roadmap.routes


def test_key_depends_on_statics_params_and_goal(scene):
    k = roadmap_key(scene, PARAMS)
    assert k == roadmap_key(tabletop(0, 8), PARAMS)
    assert k != roadmap_key(scene, dataclasses.replace(PARAMS, seed=4))
    assert k != roadmap_key(scene, dataclasses.replace(PARAMS, collision=CollisionOptions(margin=0.01)))
    moved = tabletop(0, 8)
    moved.statics[0].pose = dataclasses.replace(moved.statics[0].pose, position=(0.61, 0.0, -0.025))
    assert k != roadmap_key(moved, PARAMS)
    other_goal = dataclasses.replace(scene, goal=dataclasses.replace(scene.goal, standoff=0.12))
    assert k != roadmap_key(other_goal, PARAMS)
    # movable objects other than the goal target are soft and do not enter the key
    shifted = tabletop(0, 8)
    o = shifted.objects[-1]
    o.pose = dataclasses.replace(o.pose, position=(o.pose.position[0] + 0.01, *o.pose.position[1:]))
    assert k == roadmap_key(shifted, PARAMS)


def test_bad_parameters_and_colliding_start_are_named(scene, reference):
    with pytest.raises(RoadmapError, match="n_routes"):
        build_roadmap(scene, dataclasses.replace(PARAMS, n_routes=0), progress=False)
    rng = np.random.default_rng(5)
    checker = StaticCollisionChecker(scene)
    for q in rng.uniform(checker.q_min, checker.q_max, (2000, 7)):
        if reference.static_collision(q):
            break
    bad = dataclasses.replace(scene, q_start=tuple(q.tolist()))
    with pytest.raises(RoadmapError, match="start configuration"):
        build_roadmap(bad, PARAMS, progress=False)


def test_approach_vertices_are_the_only_way_into_the_goals():
    """approach_distance > 0: each goal's one neighbour is its approach vertex, whose TCP stands the
    distance back along the goal's approach axis with the same orientation; routes end on that edge."""
    sc = tabletop_instance(2)
    d = 0.08
    rm = build_roadmap(
        sc, dataclasses.replace(PARAMS, n_nodes=300, approach_distance=d, approach_steps=1), progress=False
    )
    kin = StaticCollisionChecker(sc).kin
    for g in rm.goals:
        (a,) = rm.neighbors[int(g)]
        assert not rm.is_goal(int(a))
        Tg, Ta = kin.tcp_poses(rm.configs[[int(g), int(a)]])
        np.testing.assert_allclose(Ta[:3, 3], Tg[:3, 3] - d * Tg[:3, 2], atol=2e-3)
        np.testing.assert_allclose(Ta[:3, :3], Tg[:3, :3], atol=1e-2)
    assert rm.routes and all(rm.is_goal(r[-1]) and rm.neighbors[r[-1]].tolist() == [r[-2]] for r in rm.routes)
    # and the default roadmap enters its goals through approach chains (issue #15)
    assert RoadmapParams().approach_distance > 0 and RoadmapParams().approach_steps >= 1
