"""One local smoke benchmark per test session, shared by the tests that check it and compare against it."""

from types import SimpleNamespace

import pytest

from experiments.cli import bench_main


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """``casco-robot bench --smoke --sweep 1 --report`` on the local pool (the default executor)."""
    tmp = tmp_path_factory.mktemp("smoke")
    out, report, cache = tmp / "res", tmp / "docs" / "benchmarks.md", tmp / "cache"
    rc = bench_main(
        [
            "--smoke",
            "--sweep",
            "1",
            "--out",
            str(out),
            "--cache-dir",
            str(cache),
            "--report",
            str(report),
            "--quiet",
        ]
    )
    return SimpleNamespace(rc=rc, out=out, report=report, cache=cache)
