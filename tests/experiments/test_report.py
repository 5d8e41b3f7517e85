import numpy as np
from scipy import stats

from experiments.report import optimal_agreement, paired_ci, table_i, table_ii


def _rec(inst, method, risk, success=True, cost=None):
    return dict(
        family="tabletop",
        instance=inst,
        method=method,
        success=success,
        realized_risk=risk,
        direct_count=1,
        cascade_count=0,
        displacement_m=0.1,
        planning_time_s=1.0,
        states=5,
        rollouts=3,
        status="optimal",
        planned_cost=risk if cost is None else cost,
    )


def test_paired_ci_is_the_t_interval():
    d = np.array([1.0, 2.0, 4.0, 3.0, 0.0])
    m, lo, hi, n = paired_ci(d)
    half = stats.t.ppf(0.975, 4) * d.std(ddof=1) / np.sqrt(5)
    assert (m, n) == (2.0, 5) and np.isclose(lo, 2 - half) and np.isclose(hi, 2 + half)
    assert paired_ci([])[3] == 0


def test_tables_use_successes_and_pairs_only():
    recs = [
        _rec(0, "casco_certain", 1),
        _rec(1, "casco_certain", 2),
        _rec(0, "shortest_soft", 5),
        _rec(1, "shortest_soft", 9, success=False),
    ]
    t1 = table_i(recs)
    assert "| tabletop | Shortest Soft | 1/2 | 5.00 |" in t1  # the failed run is not in the median
    t2 = table_ii(recs)
    assert "| tabletop | Shortest Soft | 1 | 4.00 [4.00, 4.00]" in t2  # only instance 0 is paired


def test_optimal_agreement_flags_disagreement():
    recs = [
        _rec(0, "casco_dijkstra", 3),
        _rec(0, "casco_hmcr", 3),
        _rec(1, "casco_dijkstra", 3),
        _rec(1, "casco_hmcr", 4),
    ]
    agree, total, bad = optimal_agreement(recs)
    assert (agree, total) == (1, 2) and "tabletop/1" in bad[0]


def test_scenario_categories_carry_the_label_tables_levels():
    from casco_robot.scenarios import CATEGORIES
    from risk.labels import LabelTable

    table = LabelTable.load()
    for c in CATEGORIES:
        assert int(table.match(c.label).category.level) == c.risk_level, c.label


def test_force_table_counts_success_at_the_limit_and_marks_old_records():
    from experiments.report import success_at, table_force

    recs = [
        dict(_rec(0, "casco_certain", 1), peak_force_n=40.0),
        dict(_rec(1, "casco_certain", 2), peak_force_n=130.0),
        dict(_rec(2, "casco_certain", 2, success=False), peak_force_n=10.0),
        _rec(0, "shortest_soft", 5),
    ]
    t = table_force(recs, limits=(100.0,))
    assert "| tabletop | CaSCo-certain (certain bound) | 2/3 | 1/3 | 85 | 130 |" in t, t  # median over the 2 successes
    assert "| tabletop | Shortest Soft | 1/1 | – |" in t  # no force recorded: not guessed
    assert success_at(recs[1], None) and not success_at(recs[1], 100.0) and success_at(recs[3], 100.0) is None


def test_all_instance_comparison_charges_a_failure_the_scenes_total_risk():
    from experiments.report import table_ii_all

    def rec(inst, method, risk, success=True):
        return _rec(inst, method, risk, success) | dict(object_risks=[1.0, 10.0, 3.0])

    recs = [
        rec(0, "casco_certain", 1),
        rec(1, "casco_certain", 2),
        rec(0, "shortest_soft", 5),
        rec(1, "shortest_soft", None, success=False),
    ]
    row = next(line for line in table_ii_all(recs).splitlines() if "Shortest Soft" in line)
    # success: (1-1, 0-1) -> mean -0.5; risk: (5-1, 14-2) -> mean 8
    assert "| tabletop | Shortest Soft | 2 | -0.50 [" in row and "| 8.00 [" in row


def test_claims_are_judged_from_the_records():
    from experiments.report import claims, wilson

    def rec(inst, method, risk, success=True, cascade=0, path=(0, 1)):
        return _rec(inst, method, risk, success) | dict(
            family="shelf", object_risks=[1.0, 10.0], cascade_count=cascade, path=list(path)
        )

    recs = []
    for i in range(6):
        recs += [
            rec(i, "casco_certain", 1.0, path=(0, 2)),
            rec(i, "direct_only_dynamic", 11.0 + i % 2, cascade=1 + i % 2),
            rec(i, "uniform_mcr", 5.0, success=i < 3),
            rec(i, "casco_dijkstra", 1.0),
            rec(i, "casco_hmcr", 1.0),
        ]
    recs.append(rec(6, "casco_certain", None, success=False))
    by = {c["claim"].split(" ")[0] + c["claim"].split(" ")[1]: c for c in claims(recs)}
    assert not by["CaSCosucceeds"]["held"] and "6/7" in by["CaSCosucceeds"]["evidence"]
    assert by["Direct-OnlyDynamic"]["held"] and "paths differ on 6" in by["Direct-OnlyDynamic"]["evidence"]
    assert by["thestatic"]["held"]
    assert not by["h_MCRneeds"]["held"]  # equal rollouts: no saving
    lo, hi = wilson(6, 7)
    assert 0.48 < lo < 0.5 and 0.97 < hi < 0.98


def test_write_report_keeps_the_hand_written_tail_and_replaces_the_tables(tmp_path):
    import json
    from pathlib import Path

    from experiments.report import HAND_WRITTEN, write_report

    shipped = Path(__file__).resolve().parents[2] / "docs" / "bench-results" / "results.jsonl"
    recs = [json.loads(line) for line in shipped.read_text().splitlines() if line.strip()]
    recs = [r for r in recs if r["instance"] in (0, 1)]
    out = tmp_path / "benchmarks.md"
    tail = f"{HAND_WRITTEN}\n\n## A run the records do not hold\n\nnotes by hand\n"
    out.write_text("# stale report\n\n## Table I: stale numbers\n\n" + tail)
    write_report(recs, out)
    text = out.read_text()
    assert "stale" not in text  # the generated part is replaced
    assert text.endswith(tail) and text.count(HAND_WRITTEN) == 1
    assert text.index("## Table III") < text.index(HAND_WRITTEN)
    write_report(recs, out)  # regenerating again carries the tail over once, unchanged
    assert out.read_text() == text
    out.write_text("# no marker\n")
    write_report(recs, out)
    assert "# no marker" not in out.read_text() and HAND_WRITTEN not in out.read_text()
