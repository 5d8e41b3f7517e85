"""Route choice (issue #15): goal region, side-entry samples, approach chains, corridor diversification, lazy start."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from casco_robot.scenarios import tabletop_instance
from planning.collision import StaticCollisionChecker
from planning.goals import GoalOptions, resolve_goal
from planning.roadmap import RoadmapError, RoadmapParams, build_roadmap, diversified_routes, side_poses
from planning.search import SearchOptions, casco_search
from planning.synthetic import make_instance

SMALL = RoadmapParams(n_nodes=300, k_neighbors=10, n_routes=5, seed=3, workers=1)


@pytest.fixture(scope="module")
def scene():
    return tabletop_instance(2)


def test_goal_region_spans_several_approach_yaws(scene):
    """The goal is a region: one pre-grasp per approach yaw, not the two solutions of the first pose."""
    goal = resolve_goal(scene, options=GoalOptions())
    axes = goal.tcp_poses[:, :3, 2]
    yaws = np.unique(np.round(np.degrees(np.arctan2(axes[:, 1], axes[:, 0]))))
    assert len(goal.configs) >= 4 and len(yaws) >= 4, yaws
    np.testing.assert_allclose(axes[:, 2], 0.0, atol=1e-6)  # every one is a horizontal side approach
    single = resolve_goal(scene, options=GoalOptions(region=False, per_pose=2))
    assert len(np.unique(np.round(single.tcp_poses[:, :3, 2], 3), axis=0)) == 1


def test_side_poses_lie_in_the_clutter_with_a_flat_hand(scene):
    rng = np.random.default_rng(0)
    p = RoadmapParams()
    T = side_poses(scene, p, 500, rng)
    base_inv = np.linalg.inv(scene.robot_base.matrix())
    z = np.concatenate(
        [
            o.local_vertices() @ (base_inv @ o.pose.matrix())[:3, :3].T + (base_inv @ o.pose.matrix())[:3, 3]
            for o in scene.objects
        ]
    )[:, 2]
    assert np.all(T[:, 2, 3] >= z.min() - 1e-9) and np.all(
        T[:, 2, 3] <= z.max() + 1e-9
    )  # between support and clutter tops
    a = T[:, :3, 2]
    assert np.all(a[:, 2] <= 1e-9) and np.all(
        a[:, 2] >= -np.sin(p.side_tilt) - 1e-9
    )  # approach near horizontal, tilted down at most
    np.testing.assert_allclose(T[:, 2, 1], 0.0, atol=1e-9)  # fingers close horizontally
    radial = np.arctan2(T[:, 1, 3], T[:, 0, 3])
    off = np.angle(np.exp(1j * (np.arctan2(a[:, 1], a[:, 0]) - radial)))
    assert np.all(np.abs(off) <= p.side_yaw_spread + 1e-9)  # pointing away from the base
    for R in T[:, :3, :3]:
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)


def test_side_samples_are_free_and_reach_their_poses(scene):
    params = dataclasses.replace(SMALL, side_fraction=0.3, focus_fraction=0.2)
    rm = build_roadmap(scene, params, progress=False)
    st = rm.stats
    assert st["nodes_side"] >= 0.5 * round(0.3 * params.n_nodes)
    first = (
        rm.num_vertices
        - params.n_nodes
        + st["nodes_uniform"]
        + st["nodes_focused"]
        + st["nodes_around_goal"]
        - (round(0.3 * params.n_nodes) - st["nodes_side"])
    )
    side = rm.configs[first : first + st["nodes_side"]]
    checker = StaticCollisionChecker(scene)
    assert checker.config_free(side).all()
    T = checker.kin.tcp_poses(side)
    assert np.all(np.abs(T[:, 2, 1]) < 0.05) and np.all(
        T[:, 2, 2] < 0.05
    )  # IK kept the flat hand and the side approach


def test_approach_chain_is_the_only_way_into_each_goal(scene):
    d, k = 0.18, 3
    rm = build_roadmap(scene, dataclasses.replace(SMALL, approach_distance=d, approach_steps=k), progress=False)
    kin = StaticCollisionChecker(scene).kin
    full = 0
    for g in rm.goals:
        chain = [int(g)]
        assert len(rm.neighbors[int(g)]) == 1  # a goal is entered only from its chain
        while len(chain) <= k:
            nb = [int(v) for v in rm.neighbors[chain[-1]] if int(v) not in chain]
            chain.append(nb[0])
            if len(rm.neighbors[chain[-1]]) > 2:
                break  # the outermost approach vertex joins the k-NN graph
            assert len(nb) == 1 and len(rm.neighbors[chain[-1]]) == 2, chain  # inner vertices: only chain edges
        full += len(chain) == k + 1
        T = kin.tcp_poses(rm.configs[chain])
        for i in range(1, len(chain)):
            np.testing.assert_allclose(T[i, :3, 3], T[0, :3, 3] - d * i / k * T[0, :3, 2], atol=3e-3)
            np.testing.assert_allclose(T[i, :3, :3], T[0, :3, :3], atol=2e-2)
    assert full >= 1
    assert rm.routes and all(rm.is_goal(r[-1]) for r in rm.routes)
    with pytest.raises(RoadmapError, match="approach_steps"):
        build_roadmap(scene, dataclasses.replace(SMALL, approach_steps=0), progress=False)


def test_corridor_penalty_sends_the_next_route_through_other_vertices():
    """Route 1 is 0-1-2-3. Edge penalties alone make 0-1-4-3 next (it shares vertex 1 and the first
    edge); penalising the route's vertices makes the disjoint, longer 0-5-6-3 next."""
    edges = np.array([(0, 1), (1, 2), (2, 3), (1, 4), (3, 4), (0, 5), (5, 6), (3, 6)])
    w = np.array([1.0, 1.0, 1.0, 1.1, 1.1, 1.3, 1.3, 1.3])
    pos = np.arange(7)[:, None] * np.array([1.0, 0.0, 0.0])  # TCP points 1 m apart: radius 0 = own vertices
    goals = np.array([3])
    plain = diversified_routes(7, edges, w, 0, goals, 2, 1.5, 50)
    corr = diversified_routes(7, edges, w, 0, goals, 2, 1.5, 50, tcp=pos, corridor_penalty=3.0, corridor_radius=0.0)
    assert plain == [[0, 1, 2, 3], [0, 1, 4, 3]]
    assert corr == [[0, 1, 2, 3], [0, 5, 6, 3]]
    # vertex 5 moved into route 1's workspace corridor (5 cm from vertex 1): the detour through it is
    # penalised as well (9.1 against 8.9), so sharing vertex 1 is the lesser evil again
    near = pos.copy()
    near[5] = pos[1] + [0.0, 0.05, 0.0]
    wide = diversified_routes(7, edges, w, 0, goals, 2, 1.5, 50, tcp=near, corridor_penalty=3.0, corridor_radius=0.1)
    assert wide == [[0, 1, 2, 3], [0, 1, 4, 3]]


@pytest.mark.parametrize("heuristic", ["certain", "max", "combined"])
def test_certain_edge_limit_skips_the_up_front_labels_and_stays_optimal(heuristic):
    for seed in range(6):
        inst = make_instance(seed)
        calls = []
        model = inst.model
        orig = model.certain_direct
        model.certain_direct = lambda e, _o=orig: calls.append(e) or _o(e)  # noqa: B023
        ref = casco_search(**inst.problem(), options=SearchOptions(heuristic=heuristic))
        n_ref = len(calls)
        calls.clear()
        lazy = casco_search(**inst.problem(), options=SearchOptions(heuristic=heuristic, certain_edge_limit=0))
        assert lazy.stats.certain_skipped and lazy.stats.certain_labels == 0
        if heuristic == "certain":  # the per-edge lazy bound: each label once, only for edges the search popped
            assert len(calls) == len(set(calls)) == lazy.stats.edge_labels <= n_ref
        else:  # max / combined run with empty labels
            assert calls == []
        assert n_ref > 0 and ref.stats.certain_labels == n_ref
        assert lazy.cost == pytest.approx(ref.cost)
    with pytest.raises(Exception, match="certain_edge_limit"):
        SearchOptions(certain_edge_limit=-1).validate()
