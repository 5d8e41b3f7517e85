"""The smoke configuration end to end: every method planned, replayed and reported from real runs."""

import json
import re

import pytest

from experiments.cli import bench_main
from experiments.report import METHOD_NAMES
from planning.baselines import METHODS


def _records(path):
    return [json.loads(l) for l in path.read_text().splitlines() if l.strip()]


def _check_report(out, report, families, n_instances):
    recs = _records(out / "results.jsonl")
    text = report.read_text()
    assert len(recs) == len(families) * n_instances * len(METHODS)
    for r in recs:
        # realized risk is the pay-once sum of the weights of the realized displaced objects
        assert r["realized_risk"] == pytest.approx(sum(r["object_risks"][i] for i in r["displaced"]))
        assert set(r["direct"]) <= set(r["displaced"]) and r["direct_count"] == len(r["direct"])
        assert r["cascade_count"] == len(r["displaced"]) - len(r["direct"])
        if r["success"]:
            assert r["edges_replayed"] == r["path_edges"] > 0 and r["failure"] is None
        if r["method"] in ("casco_dijkstra", "casco_hmcr", "casco_certain", "direct_only_dynamic") and r["success"]:
            # the model's prediction is what the fresh replay realizes (deterministic physics)
            assert r["predicted_risk"] == pytest.approx(r["realized_risk"])
    for fam in families:
        for m in METHODS:
            ok = sum(r["success"] for r in recs if r["family"] == fam and r["method"] == m)
            row = re.search(rf"^\| {fam} \| {re.escape(METHOD_NAMES[m])} \| (\d+)/(\d+) \|", text, re.M)
            assert row, (fam, m)
            assert (int(row.group(1)), int(row.group(2))) == (ok, n_instances)
    assert "Table II" in text and "Table III" in text and "Roadmap sweep" in text
    assert "Success by blocked criterion" in text and all(
        r["peak_force_n"] == max(r["edge_peak_forces"], default=0.0) for r in recs
    )
    assert (report.parent / f"{report.stem}_risk.png").stat().st_size > 1000
    assert (report.parent / f"{report.stem}_effort.png").stat().st_size > 1000
    assert "Total wall time" in text and "no GPU" in text
    # reproducibility: every record and every runs.jsonl line names the machine and the package versions
    from importlib import metadata

    mujoco = f"mujoco {metadata.version('mujoco')}"
    assert all(mujoco in r["environment"] and "CPU cores" in r["environment"] for r in recs)
    runs = _records(out / "runs.jsonl")
    assert runs and all(mujoco in r["software"] and "CPU cores" in r["machine"] for r in runs)
    assert f"- Software: {runs[-1]['software']}." in text
    return recs


def test_smoke_bench_runs_every_method_and_reports(smoke_run):
    out, report = smoke_run.out, smoke_run.report
    assert smoke_run.rc == 0
    recs = _check_report(out, report, ["shelf", "tabletop"], 2)
    sweep = _records(out / "sweep.jsonl")
    assert {r["roadmap_seed"] for r in sweep} == {1} and len(sweep) == 2 * len(METHODS)
    # every smoke instance needs contact: Collision-Free finds no route on any of them. The instances
    # are verified solvable at N = 1200, not on this small roadmap; but CaSCo is optimal over the
    # simple paths of whatever roadmap it gets, so wherever some method's simple path succeeds in
    # replay (same model), CaSCo succeeds too with a realized risk no higher
    assert all(r["status"] == "no path" for r in recs if r["method"] == "collision_free")
    assert sum(r["success"] for r in recs if r["method"] == "casco_certain") >= 1
    for fam in ("shelf", "tabletop"):
        for i in (0, 1):
            casco = next(
                r for r in recs if r["family"] == fam and r["instance"] == i and r["method"] == "casco_certain"
            )
            for r in recs:
                if r["family"] == fam and r["instance"] == i and r["success"] and len(set(r["path"])) == len(r["path"]):
                    assert casco["success"] and casco["realized_risk"] <= r["realized_risk"] + 1e-9, (
                        fam,
                        i,
                        r["method"],
                    )
    # optimal variants agree on every instance they all solved
    for fam in ("shelf", "tabletop"):
        for i in (0, 1):
            costs = {
                r["planned_cost"]
                for r in recs
                if r["family"] == fam
                and r["instance"] == i
                and r["method"] in ("casco_dijkstra", "casco_hmcr", "casco_certain")
                and r["status"] == "optimal"
            }
            assert len(costs) <= 1, (fam, i, costs)


@pytest.mark.slow
def test_full_scale_bench(tmp_path):
    """The issue's full configuration on both families (20 instances, N = 1200, K = 15, 300 s): hours."""
    out, report = tmp_path / "res", tmp_path / "benchmarks.md"
    assert (
        bench_main(
            [
                "--instances",
                "20",
                "--nodes",
                "1200",
                "--routes",
                "15",
                "--budget",
                "300",
                "--sweep",
                "20",
                "--out",
                str(out),
                "--report",
                str(report),
                "--quiet",
            ]
        )
        == 0
    )
    _check_report(out, report, ["shelf", "tabletop"], 20)
