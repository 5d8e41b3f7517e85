"""The CaSCo search on MuJoCo scenes: the paper's cascade example, variants agreeing on a 200-node roadmap
of a 6-object shelf scene, certain-displacement labels confirmed by rollouts (the bulk of that check,
over random tabletop edges, is tests/planning/test_rollout_soundness.py; its >= 1,000-label version
is the slow test here)."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from casco_robot.objectsets import bits
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.scenarios import category, make_object, shelf_instance
from casco_robot.scene import Goal
from planning.baselines import run_method
from planning.heuristics import HEURISTICS
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.roadmap import Roadmap, RoadmapParams
from planning.rollout import MujocoTransitionModel, RolloutOptions
from risk.levels import RiskWeights
from tests.planning.test_rollout import Z_PUSH, scene_of, tcp_down

W = RiskWeights()


def hand_roadmap(configs: np.ndarray, edges, start: int, goal: int) -> Roadmap:
    """A Roadmap over hand-chosen IK vertices (joint-space edge lengths), every edge listed once."""
    n = len(configs)
    adj: list[list[int]] = [[] for _ in range(n)]
    for u, v in edges:
        adj[u].append(v)
        adj[v].append(u)
    neighbors = [np.array(sorted(a), dtype=int) for a in adj]
    lengths = [np.array([float(np.linalg.norm(configs[u] - configs[v])) for v in nb]) for u, nb in enumerate(neighbors)]
    return Roadmap(configs, neighbors, lengths, start, np.array([goal]), [], RoadmapParams(), "hand-made")


@functools.cache
def cascade_scene():
    """The paper's cascade example. A low-risk box (risk w[1]) stands in front of a fragile wine glass
    (risk w[3]). Both routes from the start (TCP at table height, 11 cm before the box) directly touch
    the box: route A (0-1-2-7, shorter) pushes it along +y into the glass, route B (0-3-4-5-6-7) goes
    around and pushes it along +x, away from the glass. Vertices are IK solutions of TCP positions."""
    rob = default_robot()

    def ik(p, seed):
        return rob.ik(tcp_down(p), seeds=[seed])

    box = make_object("box", category("cardboard box"), 0.5, -0.05)
    glass = make_object("glass", category("wine glass"), 0.5, 0.12)
    scene = scene_of([box, glass])
    q0 = ik((0.5, -0.16, Z_PUSH), Q_HOME)
    q1 = ik((0.5, 0.03, Z_PUSH), q0)  # A: push the box 8 cm along +y, into the glass
    q2 = ik((0.5, 0.03, 0.30), q1)
    q3 = ik((0.36, -0.16, Z_PUSH), q0)  # B: around the box ...
    q4 = ik((0.36, -0.05, Z_PUSH), q3)
    q5 = ik((0.56, -0.05, Z_PUSH), q4)  # ... and push it along +x
    q6 = ik((0.56, -0.05, 0.30), q5)
    q7 = ik((0.5, 0.0, 0.40), q2)
    configs = np.array([q0, q1, q2, q3, q4, q5, q6, q7])
    edges = [(0, 1), (1, 2), (2, 7), (0, 3), (3, 4), (4, 5), (5, 6), (6, 7)]
    risks = np.array([W[1], W[3]])
    return scene, hand_roadmap(configs, edges, 0, 7), risks


ROUTE_A, ROUTE_B = [0, 1, 2, 7], [0, 3, 4, 5, 6, 7]


@pytest.fixture(scope="module")
def cascade_planner():
    scene, roadmap, risks = cascade_scene()
    with Planner(scene, risks, PlannerOptions(graph="roadmap", cache_dir=None), roadmap=roadmap) as pl:
        yield pl


def test_cascade_example_physics_as_described(cascade_planner):
    # Route A: the box is displaced directly and the glass through the cascade; route B touches only the box.
    model, x0 = cascade_planner.model, cascade_planner.scene.arrangement()
    for route, expect_cascade in ((ROUTE_A, 0b10), (ROUTE_B, 0)):
        x, direct, cascade = x0, 0, 0
        for e in zip(route, route[1:]):
            tr = model.simulate(x, e)
            assert tr.ok, (e, tr.failure, tr.detail)
            x, direct, cascade = tr.arrangement, direct | tr.direct, cascade | tr.cascade
        assert direct == 0b01 and cascade == expect_cascade, (route, direct, cascade)
    lengths = [sum(cascade_planner.graph.length(u, w) for u, w in zip(r, r[1:])) for r in (ROUTE_A, ROUTE_B)]
    assert lengths[0] < lengths[1]  # the cascading route is the shorter one


@pytest.mark.parametrize("heuristic", HEURISTICS)
def test_casco_takes_the_route_without_the_cascade(cascade_planner, heuristic):
    res = cascade_planner.plan(planner_search_options(heuristic=heuristic)).search
    assert res.status == "optimal" and res.path == ROUTE_B
    assert res.cost == res.risk == W[1] and all(c == 0 for c in res.cascade)


def test_direct_only_dynamic_does_not_see_the_difference(cascade_planner):
    base = planner_search_options(length_optimal=True)  # equal planned costs: the shorter route wins the tie
    direct = run_method(cascade_planner, "direct_only_dynamic", base)
    assert direct.status == "optimal" and direct.path == ROUTE_A
    assert direct.planned_cost == W[1]  # it charges only the box on either route ...
    assert direct.search.risk == W[1] + W[3]  # ... and its route knocks the glass over through the box
    for method in ("casco_dijkstra", "casco_hmcr", "casco_certain"):
        res = run_method(cascade_planner, method, base)
        assert res.path == ROUTE_B and res.planned_cost == W[1], method


@pytest.mark.parametrize("target", ["glass", "box"])
def test_a_route_that_displaces_the_target_is_refused(target):
    # The goal is a pre-grasp of the glass (or of the box). With the glass at risk 0 the cheapest route is A
    # (the shorter, pushing the box into the glass): it displaces the glass, so with the glass as the target
    # it fails ("target_displaced") and the plan takes B. Both routes push the box: with the box as the
    # target there is no plan at all.
    scene, roadmap, _ = cascade_scene()
    scene = replace(scene, goal=Goal.at_object(target))
    risks = np.array([W[1], 0.0])
    with Planner(scene, risks, PlannerOptions(graph="roadmap", cache_dir=None), roadmap=roadmap) as pl:
        res = pl.plan(planner_search_options(length_optimal=True)).search
        x0 = scene.arrangement()
        first = pl.model.simulate(x0, (0, 1))
    if target == "glass":
        assert first.failure == "target_displaced" and "'glass'" in first.detail  # A's first edge
        assert res.status == "optimal" and res.path == ROUTE_B and res.risk == W[1]
        assert res.stats.failure_kinds.get("target_displaced", 0) >= 1
    else:
        assert first.failure == "target_displaced" and "'box'" in first.detail
        assert not res.found and res.status == "no path"


@pytest.mark.parametrize("routes", [[ROUTE_A], [ROUTE_B]])
def test_whole_roadmap_search_seeded_by_the_routes_optimum(routes):
    # graph "roadmap" first solves the routes union; its route is the incumbent of the whole-roadmap search,
    # which replaces it only by a strictly better one: here the cascade route A is beaten by B, B is kept.
    from dataclasses import replace

    scene, roadmap, risks = cascade_scene()
    roadmap = replace(roadmap, routes=[list(r) for r in routes])
    with Planner(scene, risks, PlannerOptions(graph="roadmap", cache_dir=None), roadmap=roadmap) as pl:
        plan = pl.plan()
        assert plan.seed is not None and plan.seed.status == "optimal" and plan.seed.path == routes[0]
        res = plan.search
        assert res.stats.seeded and res.status == "optimal" and res.path == ROUTE_B and res.cost == W[1]
        assert res.stats.first_route_s is not None and res.stats.upper_bound == W[1]
    opts = PlannerOptions(graph="roadmap", seed_from_routes=False, cache_dir=None)
    with Planner(scene, risks, opts, roadmap=roadmap) as pl:
        plan = pl.plan()
        assert plan.seed is None and not plan.search.stats.seeded and plan.search.path == ROUTE_B


# -- a shelf scene (6 objects) on a 200-node roadmap (search graph: the union of its 15 routes) -------


@pytest.fixture(scope="module")
def shelf_planner(tmp_path_factory):
    # Optimum 2 (two level-1 objects, weight 1 each) among 15 feasible routes whose risks range from 2 to 27,
    # checked against every simple path by tests/planning/test_optimality_oracle.py (-m slow).
    scene = shelf_instance(7)
    risks = np.array([W[o.risk_level] for o in scene.objects])
    opts = PlannerOptions(
        roadmap=RoadmapParams(n_nodes=200, n_routes=15), cache_dir=str(tmp_path_factory.mktemp("roadmaps"))
    )
    with Planner(scene, risks, opts) as pl:
        yield pl


def test_shelf_scene_all_variants_return_the_same_risk(shelf_planner):
    pl = shelf_planner
    assert 5 <= len(pl.scene.objects) <= 8 and pl.roadmap.num_vertices >= 200
    results = {}
    for h in HEURISTICS:
        results[h] = pl.plan(planner_search_options(heuristic=h, time_budget_s=120.0)).search
    results["certain, batch 3"] = pl.plan(planner_search_options(heuristic="certain", batch_size=3)).search
    results["zero, length-optimal"] = pl.plan(planner_search_options(heuristic="zero", length_optimal=True)).search
    costs = {k: r.cost for k, r in results.items()}
    assert all(r.status == "optimal" for r in results.values()), {k: r.status for k, r in results.items()}
    assert set(costs.values()) == {2 * W[1]}, costs
    for r in results.values():
        assert len(set(r.path)) == len(r.path)  # simple paths
        assert r.path[0] == pl.roadmap.start and pl.roadmap.is_goal(r.path[-1])
    # replaying the route through the model reproduces its reported risk
    r = results["certain"]
    x, paid = pl.scene.arrangement(), 0
    for e in zip(r.path, r.path[1:]):
        tr = pl.model.simulate(x, e)
        assert tr.ok
        x, paid = tr.arrangement, paid | tr.displaced
    assert sum(pl.risks[i] for i in bits(paid)) == r.cost


def test_batches_hold_physics_rollouts_only(shelf_planner):
    """With batching, the search answers contact-free entries through the model's shortcut on the
    spot, so what reaches simulate_batch is real rollouts; the optimum is unchanged."""
    pl = shelf_planner
    ref = pl.plan(planner_search_options(heuristic="certain")).search
    sent = []
    model = pl.model
    orig = model.simulate_batch

    def spy(queries):
        sent.extend(queries)
        return orig(queries)

    model.simulate_batch = spy
    try:
        res = pl.plan(planner_search_options(heuristic="certain", batch_size=2)).search
    finally:
        del model.simulate_batch
    assert res.status == "optimal" and res.cost == ref.cost
    assert sent and all(model.shortcut_answer(x, e) is None for x, e in sent)
    assert res.stats.rollouts == ref.stats.rollouts and res.stats.simulation_batches < ref.stats.simulation_batches


def certain_labels_confirmed(scene, configs, edges, workers=2) -> tuple[int, int, list]:
    """Roll out every edge with a certain label from X0: (labels, labels on successful rollouts, violations)."""
    with MujocoTransitionModel(scene, configs, RolloutOptions(shortcut=False, workers=workers)) as tm:
        labelled = [(e, tm.certain_direct(e)) for e in edges]
        labelled = [(e, c) for e, c in labelled if c]
        x0 = scene.arrangement()
        results = tm.simulate_batch([(x0, e) for e, _ in labelled])
    labels = [(e, i, r) for (e, c), r in zip(labelled, results) for i in bits(c)]
    bad = [(e, i, r.failure) for e, i, r in labels if r.ok and not r.displaced >> i & 1]
    return len(labels), sum(r.ok for _, _, r in labels), bad


def test_certain_labels_of_the_search_graph_confirmed_by_rollouts(shelf_planner):
    # The labels the certain heuristic used on this scene (both directions of every searched edge).
    pl = shelf_planner
    n, ok, bad = certain_labels_confirmed(pl.scene, pl.roadmap.configs, list(pl.graph.edges()))
    assert bad == [] and n > 0, (n, ok, bad)


def pushes_through_objects(scene, n_edges: int, seed: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Edges that drive the hand through an object: the TCP (pointing down, 2-5 cm above the table) starts
    12 cm from a random object's centre and ends 0-3 cm past it, offset sideways by up to 2 cm.
    Returns (vertex configs, edges); each edge has its own two vertices."""
    from casco_robot.errors import CascoError

    rng = np.random.default_rng(seed)
    rob = default_robot()
    configs, edges = [], []
    while len(edges) < n_edges:
        obj = scene.objects[int(rng.integers(len(scene.objects)))]
        c = np.asarray(obj.pose.position)
        a = rng.uniform(0, 2 * np.pi)
        d, side = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
        z = np.array([0.0, 0.0, rng.uniform(0.02, 0.05) - c[2]])
        off = rng.uniform(-0.02, 0.02) * side
        try:
            q0 = rob.ik(tcp_down(c - 0.12 * d + off + z), seeds=[Q_HOME])
            q1 = rob.ik(tcp_down(c + rng.uniform(0.0, 0.03) * d + off + z), seeds=[q0])
        except CascoError:
            continue
        if np.abs(q1 - q0).max() > 0.5:  # a branch switch, not a short push
            continue
        configs += [q0, q1]
        edges.append((len(configs) - 2, len(configs) - 1))
    return np.array(configs), edges


@pytest.mark.slow
def test_certain_labels_confirmed_by_rollouts_over_1000_labels():
    # Pushes through the objects of cluttered tabletops, enough for >= 1,000 (edge, object) labels; every
    # label on a successful rollout is displaced (a failed rollout is allowed by the label's definition).
    from casco_robot.scenarios import tabletop

    total, on_success = 0, 0
    for seed in (3, 4, 5):
        scene = tabletop(seed=seed, n_objects=8)
        configs, edges = pushes_through_objects(scene, 650, seed)
        n, ok, bad = certain_labels_confirmed(scene, configs, edges)
        assert bad == [], (seed, bad[:5])
        total, on_success = total + n, on_success + ok
    print(f"certain labels: {total}, on successful rollouts: {on_success}, violated: 0")
    assert total >= 1000 and on_success >= 300, (total, on_success)


@pytest.mark.parametrize("heuristic", ["certain", "zero"])
def test_speculative_rollout_threads_change_no_answer(shelf_planner, heuristic, monkeypatch):
    """With a rollout thread the search names its likely next transitions and the thread simulates them
    meanwhile; the search still asks for exactly what it would alone: the same route, arrangements, sets
    and rollout count, bit for bit, with some of its rollouts taken from the thread."""
    import planning.speculation as sp

    pl = shelf_planner
    runs = {}
    monkeypatch.setattr(sp, "_CORE_SHARE", [1.0])  # as on free cores: speculation runs however busy the machine
    for workers in (1, 2):
        opts = PlannerOptions(rollout=RolloutOptions(workers=workers), cache_dir=None)
        with Planner(pl.scene, pl.risks, opts, roadmap=pl.roadmap) as p:
            runs[workers] = (p.plan(planner_search_options(heuristic=heuristic)).search, p.model.stats)
    (one, st1), (two, st2) = runs[1], runs[2]
    assert one.status == two.status == "optimal"
    assert (two.path, two.cost, two.direct, two.cascade) == (one.path, one.cost, one.direct, one.cascade)
    assert [a.key for a in two.arrangements] == [a.key for a in one.arrangements]
    assert two.stats.rollouts == one.stats.rollouts and two.stats.iterations == one.stats.iterations
    assert st1.speculative == 0 and st2.speculative_used > 0
    # every rollout the thread ran and the search took is one the search counted
    assert st2.rollouts >= one.stats.rollouts >= st2.speculative_used
    assert st2.speculative >= st2.speculative_used
