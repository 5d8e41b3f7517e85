"""The local pool's life cycle (workers die with the driver, the driver alone writes, Ctrl-C is one line); executor arguments."""

import collections
import json
import os
import signal
import sys
import time

import pytest

from experiments.cli import bench_main
from experiments.runner import BenchConfig
from tests.experiments.benchproc import alive, descendants, group, keys, lines, start_bench, wait_for_records

METHODS = ["shortest_soft", "casco_dijkstra", "casco_certain"]
CONFIG = BenchConfig(n_nodes=150, n_routes=3, budget_s=10).name


def _args(tmp_path):
    return [
        "--family",
        "tabletop",
        "--instances",
        "2",
        "--nodes",
        "150",
        "--routes",
        "3",
        "--budget",
        "10",
        "--methods",
        *METHODS,
        "--workers",
        "2",
        "--out",
        str(tmp_path / "res"),
        "--cache-dir",
        str(tmp_path / "cache"),
        "--quiet",
    ]


def _gone(pids: set[int], timeout: float) -> set[int]:
    t0 = time.monotonic()
    while alive(pids) and time.monotonic() - t0 < timeout:
        time.sleep(0.1)
    return alive(pids)


def test_killed_driver_takes_its_workers_and_the_rerun_neither_duplicates_nor_loses(tmp_path):
    out = tmp_path / "res" / "results.jsonl"
    proc = start_bench(_args(tmp_path))
    wait_for_records(out, 1, proc)
    workers = descendants(proc.pid)
    assert workers, "the pool has no worker processes"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not _gone(workers, 10.0), "workers outlived the killed driver"
    kept = lines(out)
    time.sleep(2.0)
    assert lines(out) == kept, "someone still writes the results after the driver died"
    assert 1 <= len(kept) < 2 * len(METHODS)
    # the rerun does exactly what is missing, once: every key once, the records kept unchanged
    rerun = start_bench(_args(tmp_path))
    _, err = rerun.communicate(timeout=600)
    assert rerun.returncode == 0, err
    assert "leaked" not in err and "Traceback" not in err, err  # a clean run of the pool warns about nothing
    assert not group(rerun.pid), "the finished run left processes behind"
    ks = keys(out)
    assert collections.Counter(ks).most_common(1)[0][1] == 1
    assert set(ks) == {("tabletop", i, m, CONFIG) for i in (0, 1) for m in METHODS}
    assert lines(out)[: len(kept)] == kept


def test_ctrl_c_stops_the_workers_with_one_line(tmp_path):
    out = tmp_path / "res" / "results.jsonl"
    proc = start_bench(_args(tmp_path))
    wait_for_records(out, 1, proc)
    workers = descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends to the foreground group on Ctrl-C
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert [ln for ln in err.splitlines() if ln.strip()] == [
        f"bench: interrupted; finished runs are recorded in {tmp_path / 'res'}; run the same command again to continue"
    ]
    assert not _gone(workers, 10.0)
    assert all(json.loads(ln)["done"] for ln in lines(out))


def test_executor_ray_without_ray_says_how_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError, as when it is not installed
    rc = bench_main(
        [
            "--family",
            "tabletop",
            "--instances",
            "1",
            "--methods",
            "shortest_soft",
            "--nodes",
            "150",
            "--routes",
            "3",
            "--executor",
            "ray",
            "--out",
            str(tmp_path / "res"),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--quiet",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "--executor ray needs Ray" in err and "pip install 'casco-robot[cluster]'" in err
    assert not (tmp_path / "res" / "results.jsonl").exists()


def test_address_needs_the_ray_executor(tmp_path):
    with pytest.raises(SystemExit, match="--address is the Ray cluster of --executor ray"):
        bench_main(["--address", "auto", "--out", str(tmp_path), "--quiet"])
