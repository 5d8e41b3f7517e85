"""bench_roadmap_search: the whole-roadmap search returns at least the routes-union optimum (real instance, -m slow)."""

from __future__ import annotations

import pytest

from experiments.bench_roadmap_search import row, run_instance
from experiments.instances import parse_instances


def test_instance_ranges_and_rows():
    assert parse_instances("0-2,5") == [0, 1, 2, 5]
    with pytest.raises(SystemExit, match="'x'"):
        parse_instances("x")
    rec = dict(family="shelf", instance=3, routes=dict(status="optimal", risk=2.0, time_s=4.0), status="budget")
    rec |= dict(risk=1.0, rollouts=10, time_s=20.0, first_rollout_s=0.3, first_route_s=4.2, lower_bound=0.0)
    assert row(rec) == "| shelf 3 | optimal 2 (4.0 s) | budget | 1 | 10 | 20.0 | 0.30 | 4.20 | 0 |"


@pytest.mark.slow
def test_whole_roadmap_holds_the_routes_optimum_within_a_short_budget(tmp_path):
    rec = run_instance("tabletop", 0, 20.0, True, str(tmp_path))
    assert rec["routes"]["risk"] is not None and rec["risk"] is not None
    assert rec["risk"] <= rec["routes"]["risk"]  # never worse than the routes union
    assert rec["status"] in ("optimal", "budget") and rec["time_s"] < 20.0 + 10.0  # a last rollout may overrun
    assert rec["first_route_s"] <= rec["routes"]["time_s"] + 5.0
