"""``casco-robot bench gap`` (experiments/reality_gap.py) on a tiny roadmap: records, resumption, the
true worlds and the report's numbers."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from casco_robot.instances import benchmark_instance
from casco_robot.world import World
from experiments.cli import bench_main
from experiments.reality_gap import (
    RESULTS_FILE,
    SECTION_BEGIN,
    SECTION_END,
    ModelError,
    draw_world,
    execute,
    identity_belief,
    plan_method,
    read_records,
    summary,
)

TINY = ["--nodes", "200", "--routes", "8", "--budget", "30"]  # 8 routes: tabletop 0 has one not pushing its target


def _gap(tmp, *extra):
    out, cache, report = tmp / "res", tmp / "cache", tmp / "docs" / "benchmarks.md"
    argv = ["gap", "--family", "tabletop", "--instances", "0", "--worlds", "1", "--methods", "casco_dijkstra"]
    argv += TINY + ["--out", str(out), "--cache-dir", str(cache), "--quiet", *extra]
    return bench_main(argv + ["--report", str(report)]), out, cache, report


@pytest.fixture(scope="module")
def gap_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gap")
    report = tmp / "docs" / "benchmarks.md"
    report.parent.mkdir(parents=True)
    report.write_text("# Benchmarks\n\nhand-written text\n", encoding="utf-8")
    rc, out, cache, report = _gap(tmp)
    return SimpleNamespace(tmp=tmp, rc=rc, out=out, cache=cache, report=report)


def test_records_are_written_for_both_loops(gap_run):
    assert gap_run.rc == 0
    rs = read_records(gap_run.out / RESULTS_FILE)
    assert sorted(r["loop"] for r in rs) == ["closed", "open"]
    for r in rs:
        assert (r["family"], r["instance"], r["world"], r["method"]) == ("tabletop", 0, 0, "casco_dijkstra")
        assert r["perceived"] and r["perceived_objects"] and len(r["truth_index"]) == len(r["perceived_objects"])
        assert r["path"] and r["planned_risk"] is not None and r["edges_executed"] >= 1
        assert r["realized_risk"] == pytest.approx(sum(r["true_risks"][i] for i in r["displaced"]))
        assert set(r["unplanned"]) == set(r["displaced"]) - set(r["planned_true"])
        assert sum(r["unplanned_by_level"]) == len(r["unplanned"])
        assert r["realized_above_planned"] == (r["realized_risk"] > r["planned_risk"] + 1e-9)
        assert len(r["mass_factors"]) == len(r["true_objects"])


def test_a_rerun_skips_what_is_recorded_and_redoes_a_cut_line(gap_run):
    path = gap_run.out / RESULTS_FILE
    lines = path.read_text().splitlines()
    before = {(r["loop"], r["realized_risk"], tuple(r["displaced"])) for r in map(json.loads, lines)}
    rc, *_ = _gap(gap_run.tmp)
    assert rc == 0 and path.read_text().splitlines() == lines  # nothing ran twice
    path.write_text(lines[0] + "\n" + lines[1][: len(lines[1]) // 2])  # an interrupted write
    rc, *_ = _gap(gap_run.tmp)
    assert rc == 0
    again = path.read_text().splitlines()
    assert len(again) == 2 and again[0] == lines[0]
    assert {(r["loop"], r["realized_risk"], tuple(r["displaced"])) for r in map(json.loads, again)} == before
    runs = (gap_run.out / "gap-runs.jsonl").read_text().splitlines()
    assert [json.loads(x)["records"] for x in runs] == [2, 0, 1]


def test_the_report_section_holds_the_records_numbers(gap_run):
    rs = read_records(gap_run.out / RESULTS_FILE)
    text = gap_run.report.read_text(encoding="utf-8")
    assert text.startswith("# Benchmarks\n\nhand-written text\n")  # what was there stays
    assert text.count(SECTION_BEGIN) == 1 and text.count(SECTION_END) == 1
    rows = {(row["method"], row["loop"]): row for row in summary(rs)}
    for r in rs:
        row = rows[("casco_dijkstra", r["loop"])]
        assert row["runs"] == row["executed"] == 1
        assert row["goal_reached"] == int(r["goal_reached"])
        assert row["realized_mean"] == pytest.approx(r["realized_risk"])
        assert row["planned_mean"] == pytest.approx(r["planned_risk"])
        assert row["above_planned"] == int(r["realized_above_planned"])
        assert row["unplanned_by_level"] == r["unplanned_by_level"]
        assert row["delta"][:3] == (0.0, 0.0, 0.0)  # CaSCo against itself
        line = next(ln for ln in text.splitlines() if f"| CaSCo-Dijkstra | {r['loop']} |" in ln)
        assert f"| {row['goal_reached']}/1 |" in line and f"| {r['realized_risk']:.2f} |" in line
        assert f"| {'/'.join(map(str, r['unplanned_by_level']))} |" in line


def test_a_world_without_model_error_realizes_the_plans_own_prediction(gap_run):
    """The plan executed open loop in the physics it was planned in: what it predicted is what happens."""
    from planning.planner import Planner, PlannerOptions
    from planning.roadmap import RoadmapParams

    scene = benchmark_instance("tabletop", 0)
    belief = identity_belief(scene)
    params = RoadmapParams(n_nodes=200, n_routes=8, seed=0, workers=1)
    with Planner(scene, belief.risks, PlannerOptions(roadmap=params, cache_dir=str(gap_run.cache))) as planner:
        mp_ = plan_method(planner, "casco_dijkstra", 30.0)
        assert mp_.plan is not None and mp_.planned_set
        world = draw_world(scene, ModelError.zero(), 0, 0)
        assert world.scene is scene
        levels = [int(o.risk_level) for o in scene.objects]
        out = execute(planner, belief, mp_, world, "open", levels, belief.risks)
    assert out["goal_reached"]
    assert (
        out["displaced"]
        == out["planned_true"]
        == sorted(int(i) for i in np.flatnonzero([mp_.planned_set >> i & 1 for i in range(len(scene.objects))]))
    )
    assert out["realized_risk"] == mp_.planned_risk and not out["realized_above_planned"]
    assert out["unplanned"] == []


def test_a_hypothesis_method_plans_on_its_ensemble_and_bounds_the_nominal(gap_run):
    """casco_hyp4 plans CaSCo-Dijkstra over four hypotheses (the nominal one of them): its optimum over the
    same graph is no lower than the nominal's (every member must complete the route, the union is paid), it
    says how it was planned, and the next method plans on the nominal model again."""
    from planning.hypotheses import EnsembleModel
    from planning.planner import Planner, PlannerOptions
    from planning.roadmap import RoadmapParams
    from planning.rollout import MujocoTransitionModel

    scene = benchmark_instance("tabletop", 0)
    belief = identity_belief(scene)
    params = RoadmapParams(n_nodes=200, n_routes=8, seed=0, workers=1)
    with Planner(scene, belief.risks, PlannerOptions(roadmap=params, cache_dir=str(gap_run.cache))) as planner:
        nominal = plan_method(planner, "casco_dijkstra", 30.0)
        hyp = plan_method(planner, "casco_hyp4", 30.0)
        assert isinstance(planner.model, EnsembleModel) and len(planner.model.members) == 4
        assert hyp.extra["hypotheses"] == 4 and hyp.extra["member_rollouts"] >= hyp.rollouts
        if hyp.plan is not None:
            assert nominal.planned_cost is not None and hyp.planned_cost >= nominal.planned_cost
            out = execute(
                planner,
                belief,
                hyp,
                draw_world(scene, ModelError(), 0, 0),
                "open",
                [int(o.risk_level) for o in scene.objects],
                belief.risks,
            )
            assert "realized_risk" in out
        plan_method(planner, "casco_dijkstra", 30.0)
        assert isinstance(planner.model, MujocoTransitionModel)


def test_a_perturbed_world_is_another_world_drawn_reproducibly():
    scene = benchmark_instance("tabletop", 0)
    err = ModelError()
    w = draw_world(scene, err, 0, 0)
    lo, hi = 1 / 1.5, 1.5
    for f in (w.mass, w.friction, w.rolling):
        assert np.all((f >= lo) & (f <= hi)) and np.ptp(f) > 0.05
    belief_world, true_world = World(scene), w.backend().world
    for i, o in enumerate(scene.objects):
        b = belief_world.object_body[i]
        assert true_world.model.body_mass[b] == pytest.approx(belief_world.model.body_mass[b] * w.mass[i], rel=1e-9)
        g = np.flatnonzero(true_world.geom_object == i)
        fb, ft = belief_world.model.geom_friction[g], true_world.model.geom_friction[g]
        assert ft[:, 0] == pytest.approx(fb[:, 0] * w.friction[i])
        assert ft[:, 1] == pytest.approx(fb[:, 1] * w.friction[i])
        assert ft[:, 2] == pytest.approx(fb[:, 2] * w.rolling[i])
        moved = np.linalg.norm(np.subtract(w.scene.objects[i].pose.position, o.pose.position))
        assert 0 < moved < 0.02 and w.scene.objects[i].pose.position[2] == o.pose.position[2]
    assert w.rest_motion_m <= 0.005
    again, other = draw_world(scene, err, 0, 0), draw_world(scene, err, 0, 1)
    assert np.array_equal(again.mass, w.mass) and np.array_equal(again.shift, w.shift)
    assert not np.allclose(other.mass, w.mass)
    assert not ModelError().is_zero and ModelError.zero().is_zero
    assert math.isclose(ModelError().mass[0], 1 / 1.5)


@pytest.mark.slow
def test_both_families_every_method_two_worlds(tmp_path):
    """A heavier run: shelf and tabletop instance 0, the four methods, two worlds, both loops."""
    out = tmp_path / "res"
    argv = ["gap", "--family", "tabletop", "shelf", "--instances", "0", "--worlds", "2"] + TINY
    rc = bench_main(argv + ["--out", str(out), "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    assert rc == 0
    rs = read_records(out / RESULTS_FILE)
    assert len(rs) == 2 * 4 * 2 * 2  # families x methods x worlds x loops: no run dropped
    assert all(("realized_risk" in r) or r.get("failure") for r in rs)
