"""Paper-style reports from run records: Tables I-III, the roadmap sweep, and plots.

A run record (one JSON line per method x instance) has at least: ``family``, ``instance``,
``method``, ``success``, ``realized_risk``, ``direct_count``, ``cascade_count``,
``displacement_m``, ``planning_time_s``, ``states``, ``rollouts``; sweep records also
``roadmap_seed``. Medians are over successful runs (as in the paper); paired differences use
the instances where both methods succeeded, with a 95% t-interval of the mean difference.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from casco_robot.jsondoc import atomic_output, write_text_atomic
from planning.baselines import METHODS

METHOD_ORDER = METHODS  # the baselines module's order: baselines first, CaSCo variants last
METHOD_NAMES = {
    "collision_free": "Collision-Free",
    "shortest_soft": "Shortest Soft",
    "uniform_mcr": "Uniform-MCR",
    "weighted_static_mcr": "Weighted Static MCR",
    "direct_only_dynamic": "Direct-Only Dynamic",
    "casco_dijkstra": "CaSCo-Dijkstra",
    "casco_hmcr": "CaSCo-h_MCR",
    "casco_fast": "CaSCo-fast (certain bound)",
}
REFERENCE = "casco_fast"
# The goal for the median planning time of the default variant on this machine (s).
TIME_GOALS = {"tabletop": 2.6, "shelf": 1.1}


def read_records(path: str | Path) -> list[dict]:
    out = []
    p = Path(path)
    if not p.exists():
        return out
    for line in p.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue  # a line cut short by an interrupted run; the runner redoes it
    return out


def _median(xs) -> float:
    xs = [x for x in xs if x is not None]
    return float(np.median(xs)) if xs else float("nan")


def paired_ci(diffs: Iterable[float]) -> tuple[float, float, float, int]:
    """Mean of paired differences and its 95% t-interval: (mean, lo, hi, n)."""
    from scipy import stats

    d = np.asarray(list(diffs), dtype=float)
    n = len(d)
    if n == 0:
        return (math.nan, math.nan, math.nan, 0)
    m = float(d.mean())
    if n == 1 or np.all(d == d[0]):
        return (m, m, m, n)
    half = float(stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / math.sqrt(n))
    return (m, m - half, m + half, n)


def _fmt(x: float, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _methods(records) -> list[str]:
    present = {r["method"] for r in records}
    return [m for m in METHOD_ORDER if m in present] + sorted(present - set(METHOD_ORDER))


def _failures(rs: list[dict]) -> str:
    """Replay failure reasons with counts, e.g. "blocked 3, no path 1"."""
    c: dict[str, int] = defaultdict(int)
    for r in rs:
        if not r["success"]:
            c[r.get("failure") or "?"] += 1
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "–"


def table_i(records: list[dict]) -> str:
    lines = ["| family | method | success | median risk | median direct | median cascade-only | median displacement (m) | stopped by budget | replay failures |", "|---|---|---|---|---|---|---|---|---|"]
    by = defaultdict(list)
    for r in records:
        by[(r["family"], r["method"])].append(r)
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            rs = by.get((fam, m), [])
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            lines.append(
                f"| {fam} | {METHOD_NAMES.get(m, m)} | {len(ok)}/{len(rs)} | {_fmt(_median(r['realized_risk'] for r in ok))} | "
                f"{_fmt(_median(r['direct_count'] for r in ok), 1)} | {_fmt(_median(r['cascade_count'] for r in ok), 1)} | {_fmt(_median(r['displacement_m'] for r in ok), 3)} | "
                f"{sum(r.get('status') == 'budget' for r in rs)} | {_failures(rs)} |"
            )
    return "\n".join(lines)


FORCE_LIMITS = (100.0,)  # N: force-based blocked settings the report evaluates besides the deviation criterion


def success_at(r: dict, force_limit: float | None) -> bool | None:
    """A record's success had its replay used ``RolloutOptions.force_limit`` (exact: see experiments.replay);
    None when the record has no peak force (written before forces were recorded)."""
    if force_limit is None:
        return bool(r["success"])
    if r.get("peak_force_n") is None:
        return None
    return bool(r["success"]) and r["peak_force_n"] <= force_limit


def table_force(records: list[dict], limits: Iterable[float] = FORCE_LIMITS) -> str:
    """Success under the deviation criterion alone (2 cm sustained) and with each force-based blocked
    setting, with the peak robot-object contact force of the successful replays."""
    limits = list(limits)
    head = "| family | method | success (deviation) | " + " | ".join(f"success at {f:.0f} N" for f in limits) + " | median peak force (N) | max peak force (N) |"
    lines = [head, "|" + "---|" * (5 + len(limits))]
    by = defaultdict(list)
    for r in records:
        by[(r["family"], r["method"])].append(r)
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            rs = by.get((fam, m), [])
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            cells = []
            for f in limits:
                got = [success_at(r, f) for r in rs]
                cells.append("–" if any(g is None for g in got) else f"{sum(got)}/{len(rs)}")
            forces = [r["peak_force_n"] for r in ok if r.get("peak_force_n") is not None]
            lines.append(f"| {fam} | {METHOD_NAMES.get(m, m)} | {len(ok)}/{len(rs)} | " + " | ".join(cells)
                         + f" | {_fmt(_median(forces), 0)} | {_fmt(max(forces), 0) if forces else '–'} |")
    return "\n".join(lines)


def _paired(records, fam, a, b, key):
    idx = {(r["instance"], r["method"]): r for r in records if r["family"] == fam}
    diffs = []
    for (inst, m), r in idx.items():
        if m != a or not r["success"]:
            continue
        rb = idx.get((inst, b))
        if rb is not None and rb["success"]:
            diffs.append(r[key] - rb[key])
    return paired_ci(diffs)


def table_ii(records: list[dict], reference: str = REFERENCE) -> str:
    """Paired mean differences (method - reference) over instances both solved."""
    keys = [("realized_risk", "risk"), ("direct_count", "direct"), ("cascade_count", "cascade-only"), ("displacement_m", "displacement (m)")]
    lines = ["| family | method | n | " + " | ".join(f"Δ {n} [95% CI]" for _, n in keys) + " |", "|---|---|---|" + "---|" * len(keys)]
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            if m == reference:
                continue
            cells, n = [], 0
            for k, _ in keys:
                mean, lo, hi, n = _paired(records, fam, m, reference, k)
                d = 3 if k == "displacement_m" else 2
                cells.append(f"{_fmt(mean, d)} [{_fmt(lo, d)}, {_fmt(hi, d)}]")
            lines.append(f"| {fam} | {METHOD_NAMES.get(m, m)} | {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def table_iii(records: list[dict], variants=("casco_dijkstra", "casco_hmcr", "casco_fast")) -> str:
    """Search effort of the optimal variants: medians and paired differences against Dijkstra."""
    lines = ["| family | variant | proved optimal | median time (s) | median states | median rollouts | Δ time vs Dijkstra [95% CI] | Δ rollouts vs Dijkstra [95% CI] |", "|---|---|---|---|---|---|---|---|"]
    for fam in sorted({r["family"] for r in records}):
        for m in variants:
            allr = [r for r in records if r["family"] == fam and r["method"] == m]
            rs = [r for r in allr if r["success"]]
            if not allr:
                continue
            if m == "casco_dijkstra":
                dt = dr = "–"
            else:
                a = _paired(records, fam, m, "casco_dijkstra", "planning_time_s")
                b = _paired(records, fam, m, "casco_dijkstra", "rollouts")
                dt = f"{_fmt(a[0])} [{_fmt(a[1])}, {_fmt(a[2])}]"
                dr = f"{_fmt(b[0], 1)} [{_fmt(b[1], 1)}, {_fmt(b[2], 1)}]"
            lines.append(
                f"| {fam} | {METHOD_NAMES.get(m, m)} | {sum(r.get('status') == 'optimal' for r in allr)}/{len(allr)} | {_fmt(_median(r['planning_time_s'] for r in rs))} | {_fmt(_median(r['states'] for r in rs), 0)} | {_fmt(_median(r['rollouts'] for r in rs), 1)} | {dt} | {dr} |"
            )
    return "\n".join(lines)


def optimal_agreement(records: list[dict], variants=("casco_dijkstra", "casco_hmcr", "casco_fast")) -> tuple[int, int, list[str]]:
    """(instances where all optimal variants returned the same planned cost, instances compared, disagreements)."""
    by = defaultdict(dict)
    for r in records:
        if r["method"] in variants and r.get("status") == "optimal":
            by[(r["family"], r["instance"])][r["method"]] = r["planned_cost"]
    agree, total, bad = 0, 0, []
    for key, costs in sorted(by.items()):
        if len(costs) < 2:
            continue
        total += 1
        if max(costs.values()) - min(costs.values()) < 1e-9:
            agree += 1
        else:
            bad.append(f"{key[0]}/{key[1]}: {costs}")
    return agree, total, bad


def checks(records: list[dict]) -> str:
    """The issue's expected outcomes, each stated as it came out in these records."""
    out = []
    casco = ("casco_dijkstra", "casco_hmcr", "casco_fast")
    for fam in sorted({r["family"] for r in records}):
        rs = [r for r in records if r["family"] == fam]
        n_inst = len({r["instance"] for r in rs})
        for m in casco:
            k = sum(r["success"] for r in rs if r["method"] == m)
            out.append(f"- {fam}: {METHOD_NAMES[m]} succeeds on {k}/{n_inst} instances.")
        ref = _median(r["realized_risk"] for r in rs if r["method"] == REFERENCE and r["success"])
        worse = [METHOD_NAMES.get(m, m) for m in _methods(rs) if m not in casco and _median(r["realized_risk"] for r in rs if r["method"] == m and r["success"]) < ref]
        out.append(f"- {fam}: median realized risk of {METHOD_NAMES[REFERENCE]} = {_fmt(ref)}; baselines with a lower median over their own successes: {', '.join(worse) or 'none'}.")
        for v in ("casco_fast", "casco_hmcr"):
            t = _paired(records, fam, v, "casco_dijkstra", "planning_time_s")
            ro = _paired(records, fam, v, "casco_dijkstra", "rollouts")
            tm = _median(r["planning_time_s"] for r in rs if r["method"] == v and r["success"])
            out.append(f"- {fam}: {METHOD_NAMES[v]} vs CaSCo-Dijkstra on {t[3]} paired instances: mean Δ time {_fmt(t[0])} s, mean Δ rollouts {_fmt(ro[0], 1)}; its median planning time {_fmt(tm)} s.")
        goal = TIME_GOALS.get(fam)
        if goal is not None:
            tm = _median(r["planning_time_s"] for r in rs if r["method"] == REFERENCE and r["success"])
            out.append(f"- {fam}: time goal for {METHOD_NAMES[REFERENCE]}: median under {goal:g} s; measured {_fmt(tm)} s: {'met' if tm < goal else 'not met'}.")
    return "\n".join(out)


def sweep_table(records: list[dict]) -> str:
    lines = ["| family | method | roadmaps | success | median risk | median time (s) | median rollouts |", "|---|---|---|---|---|---|---|"]
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            rs = [r for r in records if r["family"] == fam and r["method"] == m]
            if not rs:
                continue
            ok = [r for r in rs if r["success"]]
            lines.append(
                f"| {fam} | {METHOD_NAMES.get(m, m)} | {len(rs)} | {len(ok)}/{len(rs)} | {_fmt(_median(r['realized_risk'] for r in ok))} | {_fmt(_median(r['planning_time_s'] for r in ok))} | {_fmt(_median(r['rollouts'] for r in ok), 1)} |"
            )
    return "\n".join(lines)


def plot_risk(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = sorted({r["family"] for r in records})
    methods = _methods(records)
    fig, axes = plt.subplots(1, len(fams), figsize=(6 * len(fams), 4.5), squeeze=False)
    for ax, fam in zip(axes[0], fams):
        data = [[r["realized_risk"] for r in records if r["family"] == fam and r["method"] == m and r["success"]] for m in methods]
        runs = [sum(r["family"] == fam and r["method"] == m for r in records) for m in methods]
        ax.boxplot([d if d else [np.nan] for d in data], showfliers=True)
        # a baseline's box covers only the instances it solved: the counts say how many
        labels = [f"{METHOD_NAMES.get(m, m)} ({len(d)}/{n})" for m, d, n in zip(methods, data, runs)]
        ax.set_xticks(range(1, len(methods) + 1), labels, rotation=35, ha="right", fontsize=8)
        ax.set_title(f"{fam}: realized risk of successful runs")
        ax.set_ylabel("realized semantic risk")
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:  # a figure interrupted half-written never replaces the last one
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def plot_effort(records: list[dict], path: Path, variants=("casco_dijkstra", "casco_hmcr", "casco_fast")) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = sorted({r["family"] for r in records})
    fig, axes = plt.subplots(2, len(fams), figsize=(6 * len(fams), 7), squeeze=False)
    for j, fam in enumerate(fams):
        for i, (key, label) in enumerate((("planning_time_s", "planning time (s)"), ("rollouts", "rollouts"))):
            ax = axes[i][j]
            vs = [v for v in variants if any(r["method"] == v for r in records)]
            data = [[r[key] for r in records if r["family"] == fam and r["method"] == v and r["success"]] for v in vs]
            ax.boxplot([d if d else [np.nan] for d in data])
            ax.set_xticks(range(1, len(vs) + 1), [METHOD_NAMES.get(v, v) for v in vs], fontsize=8)
            if any(x > 0 for d in data for x in d):  # log scale needs a positive value (a smoke run may need no rollout)
                ax.set_yscale("log")
            ax.set_title(f"{fam}: {label}")
            ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:  # a figure interrupted half-written never replaces the last one
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def write_report(records: list[dict], out: Path, sweep: list[dict] | None = None, header: str = "") -> Path:
    """Markdown report with Tables I-III, the sweep and plots beside it. Returns the Markdown path."""
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.with_suffix("")
    risk_png = stem.parent / f"{stem.name}_risk.png"
    effort_png = stem.parent / f"{stem.name}_effort.png"
    plot_risk(records, risk_png)
    plot_effort(records, effort_png)
    agree, total, bad = optimal_agreement(records)
    parts = [
        header,
        "## Table I: realized outcomes (medians over successful runs)",
        table_i(records),
        "\n## Success by blocked criterion",
        "Deviation: blocked = a robot point off its commanded place by more than 2 cm for 0.2 s (or 6 cm at once). "
        "At F N: additionally blocked when a robot-object contact force exceeds F (the Franka's reflex).\n",
        table_force(records),
        f"\n## Table II: paired mean differences against {METHOD_NAMES[REFERENCE]}",
        "Positive = the method displaced more (risk, objects, metres) than CaSCo on the same instance.\n",
        table_ii(records),
        "\n## Table III: search effort of the optimal variants",
        table_iii(records),
        f"\nOptimal variants agree on planned risk on {agree}/{total} instances where at least two proved optimality." + ("" if not bad else " Disagreements: " + "; ".join(bad)),
        "\n## Expected outcomes, as they came out",
        checks(records),
    ]
    if sweep:
        parts += ["\n## Roadmap sweep (one layout, independently sampled roadmaps)", sweep_table(sweep)]
    parts += [f"\n![realized risk]({risk_png.name})", f"\n![search effort]({effort_png.name})", ""]
    write_text_atomic(out, "\n\n".join(p for p in parts if p is not None))
    return out
