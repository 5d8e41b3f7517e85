"""Paper-style reports from run records: Tables I-III, the roadmap sweep, and plots.

A run record (one JSON line per method x instance) has at least: ``family``, ``instance``,
``method``, ``success``, ``realized_risk``, ``direct_count``, ``cascade_count``,
``displacement_m``, ``planning_time_s``, ``states``, ``rollouts``; sweep records also
``roadmap_seed``. Medians are over successful runs (as in the paper); paired differences use
the instances where both methods succeeded, with a 95% t-interval of the mean difference.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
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
    "casco_certain": "CaSCo-certain (certain bound)",
}
REFERENCE = "casco_certain"
OPTIMAL_VARIANTS = ("casco_dijkstra", "casco_hmcr", "casco_certain")


def read_records(path: str | Path) -> list[dict]:
    import warnings

    from experiments.records import ResultsFileWarning, read_jsonl, skipped_lines_message

    lines, problems = read_jsonl(path)  # bytes, line by line: a binary tail is a skipped line, not a traceback
    if problems:  # a line cut short by an interrupted run, or garbage; the runner redoes its run
        warnings.warn(
            skipped_lines_message(path, problems, "the report leaves them out"), ResultsFileWarning, stacklevel=2
        )
    return [r for _, r in lines]


def _median(xs: Iterable[float | None]) -> float:
    vals = [x for x in xs if x is not None]
    return float(np.median(vals)) if vals else float("nan")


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


def _methods(records: list[dict]) -> list[str]:
    present = {r["method"] for r in records}
    return [m for m in METHOD_ORDER if m in present] + sorted(present - set(METHOD_ORDER))


def _failures(rs: list[dict]) -> str:
    """Replay failure reasons with counts, e.g. "blocked 3, no path 1"."""
    c: dict[str, int] = defaultdict(int)
    for r in rs:
        if not r["success"]:
            c[r.get("failure") or "?"] += 1
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "–"


def _groups(records: list[dict]) -> Iterator[tuple[str, str, list[dict]]]:
    """(family, method, its records) in report order, for every pair that has records."""
    by: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in records:
        by[(r["family"], r["method"])].append(r)
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            if by.get((fam, m)):
                yield fam, m, by[(fam, m)]


def table_i(records: list[dict]) -> str:
    lines = [
        "| family | method | success | median risk | median direct | median cascade-only | median displacement (m) | stopped by budget | replay failures |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fam, m, rs in _groups(records):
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
    head = (
        "| family | method | success (deviation) | "
        + " | ".join(f"success at {f:.0f} N" for f in limits)
        + " | median peak force (N) | max peak force (N) |"
    )
    lines = [head, "|" + "---|" * (5 + len(limits))]
    for fam, m, rs in _groups(records):
        ok = [r for r in rs if r["success"]]
        cells = []
        for f in limits:
            got = [success_at(r, f) for r in rs]
            cells.append("–" if any(g is None for g in got) else f"{sum(bool(g) for g in got)}/{len(rs)}")
        forces = [r["peak_force_n"] for r in ok if r.get("peak_force_n") is not None]
        lines.append(
            f"| {fam} | {METHOD_NAMES.get(m, m)} | {len(ok)}/{len(rs)} | "
            + " | ".join(cells)
            + f" | {_fmt(_median(forces), 0)} | {_fmt(max(forces), 0) if forces else '–'} |"
        )
    return "\n".join(lines)


def _paired(records: list[dict], fam: str, a: str, b: str, key: str) -> tuple[float, float, float, int]:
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
    keys = [
        ("realized_risk", "risk"),
        ("direct_count", "direct"),
        ("cascade_count", "cascade-only"),
        ("displacement_m", "displacement (m)"),
    ]
    lines = [
        "| family | method | n | " + " | ".join(f"Δ {n} [95% CI]" for _, n in keys) + " |",
        "|---|---|---|" + "---|" * len(keys),
    ]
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


def failure_penalty(record: dict) -> float:
    """The risk charged to a failed run in the all-instance comparison: every object of the scene displaced."""
    return float(sum(record.get("object_risks") or [])) if record.get("object_risks") else math.nan


def _charged_risk(r: dict) -> float:
    return float(r["realized_risk"]) if r["success"] else failure_penalty(r)


def _all_instances(
    records: list[dict], fam: str, a: str, b: str
) -> tuple[tuple[float, float, float, int], tuple[float, float, float, int]]:
    """Per instance both methods ran on: (success_a - success_b, charged risk a - charged risk b)."""
    idx = {(r["instance"], r["method"]): r for r in records if r["family"] == fam}
    ds, dr = [], []
    for (inst, m), r in idx.items():
        rb = idx.get((inst, b))
        if m != a or rb is None:
            continue
        ds.append(float(r["success"]) - float(rb["success"]))
        dr.append(_charged_risk(r) - _charged_risk(rb))
    return paired_ci(ds), paired_ci(dr)


def table_ii_all(records: list[dict], reference: str = REFERENCE) -> str:
    """Every instance counts: success-rate difference and risk with a failure charged as the scene's total risk."""
    lines = [
        "| family | method | n | success rate − CaSCo's [95% CI] | Δ risk, failure = all objects displaced [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for fam in sorted({r["family"] for r in records}):
        for m in _methods(records):
            if m == reference:
                continue
            s_, r_ = _all_instances(records, fam, m, reference)
            lines.append(
                f"| {fam} | {METHOD_NAMES.get(m, m)} | {s_[3]} | {_fmt(s_[0])} [{_fmt(s_[1])}, {_fmt(s_[2])}] | {_fmt(r_[0])} [{_fmt(r_[1])}, {_fmt(r_[2])}] |"
            )
    return "\n".join(lines)


def wilson(k: int, n: int) -> tuple[float, float]:
    """95% Wilson score interval of a success rate k/n."""
    if n == 0:
        return (math.nan, math.nan)
    z, p = 1.959964, k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, c - h), min(1.0, c + h))


def table_iii(records: list[dict], variants: Sequence[str] = OPTIMAL_VARIANTS) -> str:
    """Search effort of the optimal variants: medians and paired differences against Dijkstra."""
    lines = [
        "| family | variant | proved optimal | median time (s) | median states | median rollouts | Δ time vs Dijkstra [95% CI] | Δ rollouts vs Dijkstra [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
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


def optimal_agreement(records: list[dict], variants: Sequence[str] = OPTIMAL_VARIANTS) -> tuple[int, int, list[str]]:
    """(instances where all optimal variants returned the same planned cost, instances compared, disagreements)."""
    by: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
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


PAPER = {
    "casco_success": "CaSCo succeeds on every instance (100%)",
    "static": "the static baselines (Uniform-MCR, Weighted Static MCR) succeed less often than CaSCo and displace more risk",
    "direct_only": "Direct-Only Dynamic realizes more risk and more cascade-only objects than CaSCo (in the paper: +7.16 risk on the shelf, +11.82 on the tabletop, intervals above zero)",
    "effort": "h_MCR needs fewer rollouts than CaSCo-Dijkstra at the same optimum",
}


def claims(records: list[dict]) -> list[dict]:
    """Each claim of the paper, per family, judged from the records: {"family", "claim", "held", "evidence"}."""
    out = []
    for fam in sorted({r["family"] for r in records}):
        rs = [r for r in records if r["family"] == fam]
        ref = [r for r in rs if r["method"] == REFERENCE]
        if not ref:
            continue
        k, n = sum(r["success"] for r in ref), len(ref)
        lo, hi = wilson(k, n)
        fails = _failures(ref)
        out.append(
            dict(
                family=fam,
                claim=PAPER["casco_success"],
                held=k == n,
                evidence=f"{METHOD_NAMES[REFERENCE]} {k}/{n} = {100 * k / n:.0f}% [95% CI {100 * lo:.0f}, {100 * hi:.0f}]; failures: {fails}",
            )
        )
        held, ev = True, []
        for m in ("uniform_mcr", "weighted_static_mcr"):
            mr = [r for r in rs if r["method"] == m]
            if not mr:
                continue
            km = sum(r["success"] for r in mr)
            (ds, dslo, dshi, nn), (dr, drlo, drhi, _) = _all_instances(records, fam, m, REFERENCE)
            pr = _paired(records, fam, m, REFERENCE, "realized_risk")
            held &= km < k and dr > 0 and (np.isnan(pr[0]) or pr[0] >= 0)
            ev.append(
                f"{METHOD_NAMES[m]} {km}/{len(mr)}, success − CaSCo's {_fmt(ds)} [{_fmt(dslo)}, {_fmt(dshi)}], "
                f"Δ risk (failure charged) {_fmt(dr)} [{_fmt(drlo)}, {_fmt(drhi)}], Δ risk on {pr[3]} both-solved {_fmt(pr[0])} [{_fmt(pr[1])}, {_fmt(pr[2])}]"
            )
        if ev:
            out.append(dict(family=fam, claim=PAPER["static"], held=held, evidence="; ".join(ev)))
        r_ = _paired(records, fam, "direct_only_dynamic", REFERENCE, "realized_risk")
        c_ = _paired(records, fam, "direct_only_dynamic", REFERENCE, "cascade_count")
        if r_[3]:
            both = [
                (_path_of(rs, i, "direct_only_dynamic"), _path_of(rs, i, REFERENCE))
                for i in sorted({r["instance"] for r in rs})
            ]
            differ = sum(1 for a, b in both if a is not None and b is not None and a != b)
            out.append(
                dict(
                    family=fam,
                    claim=PAPER["direct_only"],
                    held=bool(r_[1] > 0 and c_[1] > 0),
                    evidence=f"on {r_[3]} both-solved instances: Δ risk {_fmt(r_[0])} [{_fmt(r_[1])}, {_fmt(r_[2])}], "
                    f"Δ cascade-only {_fmt(c_[0])} [{_fmt(c_[1])}, {_fmt(c_[2])}]; paths differ on {differ} instances",
                )
            )
        t_ = _paired(records, fam, "casco_hmcr", "casco_dijkstra", "rollouts")
        if t_[3]:
            out.append(
                dict(
                    family=fam,
                    claim=PAPER["effort"],
                    held=bool(t_[2] < 0),
                    evidence=f"Δ rollouts h_MCR − Dijkstra on {t_[3]} instances {_fmt(t_[0], 1)} [{_fmt(t_[1], 1)}, {_fmt(t_[2], 1)}]",
                )
            )
    return out


def _path_of(rs: list[dict], inst: int, method: str) -> tuple[int, ...] | None:
    for r in rs:
        if r["instance"] == inst and r["method"] == method:
            return tuple(r.get("path") or ())
    return None


def checks(records: list[dict]) -> str:
    """The paper's claims as held / not held from these records, then the variants' agreement and time."""
    out = [
        f"- **{'held' if c['held'] else 'not held'}** ({c['family']}): {c['claim']}. {c['evidence']}."
        for c in claims(records)
    ]
    for fam in sorted({r["family"] for r in records}):
        rs = [r for r in records if r["family"] == fam]
        for v in ("casco_certain", "casco_hmcr"):
            t = _paired(records, fam, v, "casco_dijkstra", "planning_time_s")
            ro = _paired(records, fam, v, "casco_dijkstra", "rollouts")
            tm = _median(r["planning_time_s"] for r in rs if r["method"] == v and r["success"])
            if t[3]:
                out.append(
                    f"- {fam}: {METHOD_NAMES[v]} vs CaSCo-Dijkstra on {t[3]} paired instances: mean Δ time {_fmt(t[0])} s, mean Δ rollouts {_fmt(ro[0], 1)}; its median planning time {_fmt(tm)} s."
                )
    return "\n".join(out)


def sweep_table(records: list[dict]) -> str:
    lines = [
        "| family | method | roadmaps | success | median risk | median time (s) | median rollouts |",
        "|---|---|---|---|---|---|---|",
    ]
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
        data = [
            [r["realized_risk"] for r in records if r["family"] == fam and r["method"] == m and r["success"]]
            for m in methods
        ]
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


def plot_effort(records: list[dict], path: Path, variants: Sequence[str] = OPTIMAL_VARIANTS) -> None:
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
            if any(
                x > 0 for d in data for x in d
            ):  # log scale needs a positive value (a smoke run may need no rollout)
                ax.set_yscale("log")
            ax.set_title(f"{fam}: {label}")
            ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    with atomic_output(path) as tmp:  # a figure interrupted half-written never replaces the last one
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


# Everything from this line on in an existing report is written by hand and kept by ``write_report``.
HAND_WRITTEN = "<!-- written by hand below this line: casco-robot bench --report keeps it -->"


def hand_written_tail(out: Path) -> str | None:
    """The hand-written part of an existing report (from the ``HAND_WRITTEN`` marker on), if any."""
    if not out.is_file():
        return None
    text = out.read_text(encoding="utf-8")
    i = text.find(HAND_WRITTEN)
    return None if i < 0 else text[i:].rstrip("\n") + "\n"


def write_report(records: list[dict], out: Path, sweep: list[dict] | None = None, header: str = "") -> Path:
    """Markdown report with Tables I-III, the sweep and plots beside it. Returns the Markdown path.

    A part of the existing report after the ``HAND_WRITTEN`` marker (notes on runs the records
    do not hold) is carried over unchanged; the generated sections above it are replaced. ValueError when
    there are no records (nothing is created)."""
    if not records:
        raise ValueError("write_report: no records to report")
    out.parent.mkdir(parents=True, exist_ok=True)
    tail = hand_written_tail(out)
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
        f"\n## Table II-b: every instance counts ({METHOD_NAMES[REFERENCE]} as reference)",
        "Differences over all instances both methods ran on, failures included: success rate (a failure is 0, a success 1) and realized risk with a failed run charged the total risk of its scene (every object displaced). Negative success / positive risk = worse than CaSCo.\n",
        table_ii_all(records),
        "\n## Table III: search effort of the optimal variants",
        table_iii(records),
        f"\nOptimal variants agree on planned risk on {agree}/{total} instances where at least two proved optimality."
        + ("" if not bad else " Disagreements: " + "; ".join(bad)),
        "\n## The paper's claims, as they came out in these records",
        checks(records),
    ]
    if sweep:
        parts += ["\n## Roadmap sweep (one layout, independently sampled roadmaps)", sweep_table(sweep)]
    parts += [f"\n![realized risk]({risk_png.name})", f"\n![search effort]({effort_png.name})", tail or ""]
    write_text_atomic(out, "\n\n".join(p for p in parts if p is not None))
    return out
