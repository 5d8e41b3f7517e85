"""``--executor ray`` on a local Ray instance (2 CPUs): the local runner's records, retries, resumption."""

import collections
import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from experiments.cli import bench_main
from experiments.runner import BenchConfig
from tests.experiments.benchproc import keys, lines, start_bench, wait_for_records

CFG = BenchConfig(n_nodes=150, n_routes=3, budget_s=10)
METHODS = ["shortest_soft", "weighted_static_mcr", "casco_dijkstra", "casco_certain"]
# what a run decides; timings and effort counters aside (the search's rollouts depend on nothing
# but the model, so they match too, and are compared)
SAME = (
    "status",
    "success",
    "failure",
    "path",
    "displaced",
    "direct",
    "planned_cost",
    "predicted_risk",
    "realized_risk",
    "direct_count",
    "cascade_count",
    "rollouts",
    "layout_seed",
    "object_risks",
    "edges_replayed",
)


ray = pytest.importorskip("ray", reason="the Ray tests need the 'cluster' extra")


def _args(tmp_path, methods=METHODS, instances=2):
    return [
        "--family",
        "tabletop",
        "--instances",
        str(instances),
        "--nodes",
        str(CFG.n_nodes),
        "--routes",
        str(CFG.n_routes),
        "--budget",
        str(CFG.budget_s),
        "--methods",
        *methods,
        "--out",
        str(tmp_path / "res"),
        "--cache-dir",
        str(tmp_path / "cache"),
        "--quiet",
    ]


def test_interrupted_ray_run_resumes_to_the_complete_set(tmp_path):
    """Ctrl-C on a Ray run (its own local instance, 2 CPUs), then the same command completes the set, each run once."""
    out = tmp_path / "res" / "results.jsonl"
    methods = ["shortest_soft", "casco_certain"]
    proc = start_bench(_args(tmp_path, methods) + ["--executor", "ray", "--workers", "2"])
    wait_for_records(out, 1, proc)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "bench: interrupted" in err and "Traceback" not in err, err
    kept = lines(out)
    assert 1 <= len(kept) < 2 * len(methods)
    rerun = start_bench(_args(tmp_path, methods) + ["--executor", "ray", "--workers", "2"])
    _, err = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, err
    ks = keys(out)
    assert collections.Counter(ks).most_common(1)[0][1] == 1
    assert set(ks) == {("tabletop", i, m, CFG.name) for i in (0, 1) for m in methods}
    assert lines(out)[: len(kept)] == kept
    run = json.loads(lines(tmp_path / "res" / "runs.jsonl")[-1])
    assert run["executor"] == "ray" and run["main"]["records"] == 2 * len(methods) - len(kept)


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _by_key(path: Path) -> dict:
    return {(r["family"], r["instance"], r["method"], r["config"]): r for r in map(json.loads, lines(path))}


def test_smoke_bench_through_ray_gives_the_local_records(tmp_path, local_ray, smoke_run):
    """The session's local smoke run (results and sweep) against the same command with --executor ray."""
    assert smoke_run.rc == 0
    assert (
        bench_main(
            [
                "--smoke",
                "--sweep",
                "1",
                "--executor",
                "ray",
                "--out",
                str(tmp_path / "ray"),
                "--cache-dir",
                str(smoke_run.cache),
                "--quiet",
            ]
        )
        == 0
    )
    for file in ("results.jsonl", "sweep.jsonl"):
        local, remote = _by_key(smoke_run.out / file), _by_key(tmp_path / "ray" / file)
        assert len(lines(tmp_path / "ray" / file)) == len(remote) == len(local) > 0
        assert set(remote) == set(local)
        for k in local:
            assert {f: remote[k].get(f) for f in SAME} == {f: local[k].get(f) for f in SAME}, k


def _task_workers() -> list[int]:
    """Ray worker processes executing a run right now (Ray titles a busy worker 'ray::<task name>')."""
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                cmd = Path(f"/proc/{d}/cmdline").read_bytes()
            except OSError:
                continue
            if cmd.startswith(b"ray::run_task"):
                pids.append(int(d))
    return pids


def test_worker_killed_mid_task_is_retried_and_recorded_once(tmp_path, local_ray):
    from experiments.ray_runner import run_ray

    out = tmp_path / "results.jsonl"
    res = {}
    t = threading.Thread(
        target=lambda: res.update(
            run_ray(out, ["tabletop"], [0, 1], METHODS, [CFG], cache_dir=str(tmp_path / "cache"), progress=False)
        )
    )
    t.start()
    killed = None
    t0 = time.monotonic()
    while killed is None and t.is_alive() and time.monotonic() - t0 < 120:
        busy = _task_workers()
        if busy and len(lines(out)) >= 1:  # mid-run: some records are in, a task is computing
            os.kill(busy[0], signal.SIGKILL)
            killed = busy[0]
        time.sleep(0.05)
    t.join(timeout=600)
    assert killed is not None, "no busy Ray worker to kill"
    assert res["failed"] == 0 and res["records"] == res["jobs"] == 2 * len(METHODS), res
    ks = keys(out)
    assert len(ks) == len(set(ks)) == 2 * len(METHODS)
    assert set(ks) == {("tabletop", i, m, CFG.name) for i in (0, 1) for m in METHODS}
