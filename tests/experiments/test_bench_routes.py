"""bench_routes: the must-show figures are computed from the records as the issue defines them."""

from __future__ import annotations

import pytest

from experiments.bench_routes import _parse_seeds, summarize


def _rec(seed, status, success, routes_ok, path, risk, dod_path, dod_risk, dod_success=True, t=1.0):
    return dict(
        family="tabletop",
        seed=seed,
        status=status,
        success=success,
        failure=None if success else "blocked",
        routes_ok=routes_ok,
        n_routes=30,
        planning_time_s=t,
        roadmap_build_s=10.0,
        path=path,
        realized_risk=risk,
        dod=dict(path=dod_path, realized_risk=dod_risk, success=dod_success),
    )


def test_summary_counts_successes_budget_stops_and_paired_risk():
    records = [
        _rec(0, "optimal", True, 6, [0, 1, 2], 3.0, [0, 1, 2], 3.0, t=2.0),
        _rec(1, "budget", True, 2, [0, 3, 2], 1.0, [0, 4, 2], 11.0, t=300.0),  # a budget stop that still replays fine
        _rec(2, "optimal", False, 0, [0, 5, 2], 0.0, [0, 5, 2], 0.0, dod_success=False, t=4.0),
        _rec(3, "no path", False, 0, [], None, [], None, dod_success=False, t=5.0),
        _rec(4, "optimal", True, 9, [0, 6, 2], 10.0, [0, 7, 2], 40.0, t=3.0),
    ]
    text, f = summarize(records)
    t = f["tabletop"]
    assert (t["layouts"], t["success"], t["budget_stops"], t["budget_stops_success"], t["no_path"]) == (5, 3, 1, 1, 1)
    assert t["routes_ok_median"] == 2 and t["routes_ok_min"] == 0
    assert t["planning_time_median_s"] == 4.0
    assert (t["both_found"], t["paths_differ"]) == (4, 2)  # seed 3 has no path; seeds 1 and 4 differ
    # paired over the layouts where both replay successfully (0, 1, 4): DOD - CaSCo = 0, 10, 30
    assert t["risk_diff_n"] == 3 and t["risk_diff_mean"] == pytest.approx(40.0 / 3)
    assert t["risk_diff_lo"] < t["risk_diff_mean"] < t["risk_diff_hi"]
    assert "3/5 (60%)" in text and "budget stops: 1" in text


def test_seed_lists():
    assert _parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
