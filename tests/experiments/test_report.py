import numpy as np
from scipy import stats

from experiments.report import optimal_agreement, paired_ci, table_i, table_ii


def _rec(inst, method, risk, success=True, cost=None):
    return dict(family="tabletop", instance=inst, method=method, success=success, realized_risk=risk, direct_count=1, cascade_count=0, displacement_m=0.1, planning_time_s=1.0, states=5, rollouts=3, status="optimal", planned_cost=risk if cost is None else cost)


def test_paired_ci_is_the_t_interval():
    d = np.array([1.0, 2.0, 4.0, 3.0, 0.0])
    m, lo, hi, n = paired_ci(d)
    half = stats.t.ppf(0.975, 4) * d.std(ddof=1) / np.sqrt(5)
    assert (m, n) == (2.0, 5) and np.isclose(lo, 2 - half) and np.isclose(hi, 2 + half)
    assert paired_ci([])[3] == 0


def test_tables_use_successes_and_pairs_only():
    recs = [_rec(0, "casco_fast", 1), _rec(1, "casco_fast", 2), _rec(0, "shortest_soft", 5), _rec(1, "shortest_soft", 9, success=False)]
    t1 = table_i(recs)
    assert "| tabletop | Shortest Soft | 1/2 | 5.00 |" in t1  # the failed run is not in the median
    t2 = table_ii(recs)
    assert "| tabletop | Shortest Soft | 1 | 4.00 [4.00, 4.00]" in t2  # only instance 0 is paired


def test_optimal_agreement_flags_disagreement():
    recs = [_rec(0, "casco_dijkstra", 3), _rec(0, "casco_hmcr", 3), _rec(1, "casco_dijkstra", 3), _rec(1, "casco_hmcr", 4)]
    agree, total, bad = optimal_agreement(recs)
    assert (agree, total) == (1, 2) and "tabletop/1" in bad[0]


def test_scenario_categories_carry_the_label_tables_levels():
    from experiments.scenarios import CATEGORIES
    from risk.labels import LabelTable

    table = LabelTable.load()
    for c in CATEGORIES:
        assert int(table.match(c.label).category.level) == c.risk_level, c.label


def test_force_table_counts_success_at_the_limit_and_marks_old_records():
    from experiments.report import success_at, table_force

    recs = [dict(_rec(0, "casco_fast", 1), peak_force_n=40.0), dict(_rec(1, "casco_fast", 2), peak_force_n=130.0),
            dict(_rec(2, "casco_fast", 2, success=False), peak_force_n=10.0), _rec(0, "shortest_soft", 5)]
    t = table_force(recs, limits=(100.0,))
    assert "| tabletop | CaSCo-fast (certain bound) | 2/3 | 1/3 | 85 | 130 |" in t, t  # median over the 2 successes
    assert "| tabletop | Shortest Soft | 1/1 | – |" in t  # no force recorded: not guessed
    assert success_at(recs[1], None) and not success_at(recs[1], 100.0) and success_at(recs[3], 100.0) is None
