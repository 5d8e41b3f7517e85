"""Smoke run of the roadmap benchmark (tiny sizes): it must run end to end and print every number."""

from experiments.bench_roadmap import main


def test_bench_roadmap_smoke(capsys):
    assert (
        main(
            [
                "--nodes",
                "60",
                "--routes",
                "3",
                "--k",
                "8",
                "--scenes",
                "tabletop",
                "--workers",
                "1",
                "--no-ompl",
                "--check-samples",
                "500",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    for needle in ("checks per second", "build, 1 process(es)", "load from cache", "routes"):
        assert needle in out
