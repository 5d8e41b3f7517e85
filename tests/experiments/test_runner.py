"""Runner: records per (family, instance, method, config), resumable after an interruption."""

import json

import pytest

from experiments import runner
from experiments.runner import BenchConfig, load_done, pending_jobs, run

CFG = BenchConfig(n_nodes=150, n_routes=3, budget_s=10)


def test_rerun_skips_done_keys_and_redoes_cut_lines(tmp_path, monkeypatch):
    out = tmp_path / "results.jsonl"
    cache = str(tmp_path / "cache")
    r1 = run(
        out, ["tabletop"], [0], ["collision_free", "shortest_soft"], [CFG], workers=1, cache_dir=cache, progress=False
    )
    assert r1["records"] == 2
    recs = [json.loads(l) for l in out.read_text().splitlines()]
    assert {r["method"] for r in recs} == {"collision_free", "shortest_soft"} and all(r["done"] for r in recs)
    assert all(r["config"] == CFG.name for r in recs)
    # an interrupted run leaves a line cut short
    with open(out, "a") as f:
        f.write(json.dumps(dict(recs[0], method="uniform_mcr"))[:40])
    calls = []
    real = runner.run_job
    monkeypatch.setattr(runner, "run_job", lambda *a: calls.append(a[2]) or real(*a))
    r2 = run(
        out,
        ["tabletop"],
        [0],
        ["collision_free", "shortest_soft", "uniform_mcr"],
        [CFG],
        workers=1,
        cache_dir=cache,
        progress=False,
    )
    assert calls == [["uniform_mcr"]] and r2["records"] == 1
    lines = out.read_text().splitlines()
    assert len(lines) == 3 and all(json.loads(l)["done"] for l in lines)  # the cut line is gone
    assert len(load_done(out)) == 3
    r3 = run(
        out,
        ["tabletop"],
        [0],
        ["collision_free", "shortest_soft", "uniform_mcr"],
        [CFG],
        workers=1,
        cache_dir=cache,
        progress=False,
    )
    assert r3 == {"jobs": 0, "records": 0, "failed": 0, "wall_time_s": pytest.approx(r3["wall_time_s"])}


def test_pending_jobs_per_config_and_unknown_method(tmp_path):
    out = tmp_path / "r.jsonl"
    out.write_text(
        json.dumps(dict(family="shelf", instance=1, method="casco_certain", config=CFG.name, done=True)) + "\n"
    )
    jobs = pending_jobs(
        out,
        ["shelf"],
        [0, 1],
        ["casco_certain"],
        [CFG, BenchConfig(n_nodes=150, n_routes=3, budget_s=10, roadmap_seed=4)],
    )
    assert [(j.instance, j.config["roadmap_seed"]) for j in jobs] == [(0, 0), (0, 4), (1, 4)]
    with pytest.raises(ValueError, match="unknown method 'astar'"):
        pending_jobs(out, ["shelf"], [0], ["astar"], [CFG])


def test_a_force_limited_configuration_is_named_apart_and_unlimited_names_stay():
    from experiments.runner import BenchConfig

    assert BenchConfig(n_nodes=1200, n_routes=30, budget_s=300).name == "N1200-K30-B300-rs0-routes"
    assert BenchConfig(n_nodes=1200, n_routes=30, budget_s=300, force_limit=100.0).name.endswith("-routes-F100")
