"""Replay evaluation: a fresh simulation reproduces CaSCo's prediction; static labels miss cascades."""

import numpy as np
import pytest

from casco_robot.objectsets import bits
from casco_robot.robot_settings import RobotSettings
from casco_robot.scenarios import shelf_instance
from experiments.replay import replay_path
from planning.baselines import StaticLabels, run_method
from planning.goals import GoalOptions
from planning.planner import Planner, PlannerOptions
from planning.roadmap import RoadmapParams
from planning.search import SearchOptions
from risk.report import risks_vector


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    scene = shelf_instance(2)  # its CaSCo path cascades into objects of nonzero risk that the static labels miss
    risks = risks_vector(scene)
    # A roadmap whose CaSCo route pushes an object into another one (the static-label test needs a
    # cascade): 200 nodes and 4 routes with the sampling before issue #15 (single pre-grasp, no
    # side-entry samples or approach chains). Replay agreement on the default graphs is what
    # experiments/bench_routes.py measures (planned = realized risk on every route found there).
    params = RoadmapParams(
        n_nodes=200,
        n_routes=4,
        workers=1,
        focus_fraction=0.45,
        side_fraction=0.0,
        approach_distance=0.0,
        corridor_penalty=1.0,
        goals=GoalOptions(max_solutions=4, per_pose=2, region=False, yaw_offsets=(0.0, 0.35, -0.35, 0.7, -0.7)),
    )
    planner = Planner(scene, risks, PlannerOptions(roadmap=params, cache_dir=str(tmp_path_factory.mktemp("cache"))))
    res = run_method(planner, "casco_certain", SearchOptions(time_budget_s=60))
    yield scene, risks, planner, res
    planner.close()


def test_casco_prediction_equals_its_replay(episode):
    scene, risks, planner, res = episode
    assert res.status == "optimal" and res.path
    rep = replay_path(scene, planner.roadmap.configs, res.path, risks, goals=list(planner.roadmap.goals))
    assert rep.success and rep.edges_replayed == len(res.path) - 1
    # deterministic physics: the fresh replay realizes exactly the predicted sets and cost
    s = res.search
    pred_direct = 0
    pred_all = 0
    for a, b in zip(s.direct, s.cascade):
        pred_direct |= a
        pred_all |= a | b
    assert rep.displaced == pred_all and rep.direct == pred_direct
    assert (
        rep.realized_risk
        == pytest.approx(res.planned_cost)
        == pytest.approx(sum(risks[i] for i in bits(rep.displaced)))
    )
    assert np.allclose(rep.final_positions, s.arrangements[-1].positions, atol=1e-6)
    assert rep.displacement_m == pytest.approx(
        np.linalg.norm(rep.final_positions - scene.arrangement().positions, axis=1).sum()
    )


def test_static_labels_miss_realized_cascades(episode):
    """Along the same route, the static labels at X0 predict fewer objects than the replay displaces:
    the cascade-only objects are exactly what a static-label baseline cannot see."""
    scene, risks, planner, res = episode
    labels = StaticLabels(planner)
    predicted = 0
    for u, v in zip(res.path[:-1], res.path[1:]):
        predicted |= labels(u, v)
    rep = replay_path(scene, planner.roadmap.configs, res.path, risks)
    unseen = rep.displaced & ~predicted
    assert rep.cascade and unseen, (bits(predicted), bits(rep.displaced))
    assert unseen & rep.cascade  # at least one object moved only through another one
    # the static cost of this route is therefore not what it realizes (here the labels also
    # count objects the sweep grazes without displacing them beyond tolerance)
    assert sum(risks[i] for i in bits(predicted)) != rep.realized_risk


def test_empty_path_is_a_failure(episode):
    scene, risks, planner, _ = episode
    rep = replay_path(scene, planner.roadmap.configs, [], risks)
    assert not rep.success and rep.failure == "no path" and rep.realized_risk == 0.0


def test_replay_records_peak_forces_and_success_at_a_force_limit_is_exact(episode):
    """success_at(F) from one unlimited replay equals a replay run with force_limit F, below and above the peak."""
    from planning.rollout import RolloutOptions

    scene, risks, planner, res = episode
    goals = list(planner.roadmap.goals)
    rep = replay_path(scene, planner.roadmap.configs, res.path, risks, goals=goals)
    assert rep.success and len(rep.edge_peak_forces) == rep.edges_replayed
    assert rep.peak_force_n == max(rep.edge_peak_forces) > 0.0  # CaSCo's path pushes something on this shelf
    for f in (0.5 * rep.peak_force_n, 1.01 * rep.peak_force_n):
        limited = replay_path(
            scene,
            planner.roadmap.configs,
            res.path,
            risks,
            goals=goals,
            options=RolloutOptions(robot=RobotSettings(force_limit=f)),
        )
        assert limited.success == rep.success_at(f)
        if not limited.success:
            assert limited.failure == "blocked"


def test_an_object_direct_on_one_edge_and_cascade_on_another_is_charged_once(monkeypatch):
    """Pay-once in the replay's own accounting, without a planner: object 0 is pushed directly on the first
    edge and moved again through another object on the second; it counts once, as direct."""
    from types import SimpleNamespace

    from casco_robot.scenarios import tabletop
    from experiments import replay

    scene = tabletop(0, 4)
    x0 = scene.arrangement()
    script = {(0, 1): (0b0001, 0b0010), (1, 2): (0b0100, 0b0001), (2, 3): (0b0000, 0b0011)}  # (direct, cascade)

    class Scripted:
        def __init__(self, *a, **k):
            pass

        def simulate(self, x, edge):
            a, b = script[edge]
            return SimpleNamespace(ok=True, failure=None, direct=a, cascade=b, arrangement=x0, peak_force=1.0)

        def close(self):
            pass

    monkeypatch.setattr(replay, "MujocoTransitionModel", Scripted)
    risks = np.array([1.0, 3.0, 10.0, 30.0])
    rep = replay_path(scene, np.zeros((4, 7)), [0, 1, 2, 3], risks, goals=[3])
    assert rep.success and rep.edges_replayed == 3
    assert rep.direct == 0b0101 and rep.cascade == 0b0010  # 0 is direct (first), 1 cascade only, 2 direct
    assert rep.displaced == 0b0111 and (rep.direct_count, rep.cascade_count) == (2, 1)
    assert rep.realized_risk == 1.0 + 3.0 + 10.0  # each displaced object once; object 3 never moved
