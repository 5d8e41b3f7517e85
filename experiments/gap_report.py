"""The reality gap's report (``casco-robot bench gap --report``): the summary rows per (family, method,
loop) and the markdown section of docs/benchmarks.md, every number from the records."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

GAP_METHODS = ("casco_dijkstra", "direct_only_dynamic", "uniform_mcr", "weighted_static_mcr")
LOOPS = ("open", "closed")
REFERENCE = "casco_dijkstra"  # CaSCo with the planner's defaults
LEVELS = 5
SECTION_BEGIN = "<!-- reality-gap: written by casco-robot bench gap --report from the records -->"
SECTION_END = "<!-- reality-gap: end -->"


def _mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if len(xs) else math.nan


def _f(x: float | None, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def executed(r: dict) -> bool:
    """A run whose plan was executed in its true world (perception and planning succeeded)."""
    return "realized_risk" in r


def _missed(r: dict) -> set[int]:
    """True object indices perception did not see (no perceived object is theirs)."""
    return {r["true_objects"].index(n) for n in r.get("missed_objects", [])}


def summary(records: list[dict], reference: str = REFERENCE) -> list[dict]:
    """One row per (family, method, loop): the report's numbers (see :func:`report_section`)."""
    from experiments.report import paired_ci

    rows = []
    order = [m for m in GAP_METHODS if any(r["method"] == m for r in records)]
    order += sorted({r["method"] for r in records} - set(order))
    for fam in sorted({r["family"] for r in records}):
        for m in order:
            for lp in LOOPS:
                rs = [r for r in records if r["family"] == fam and r["method"] == m and r["loop"] == lp]
                if not rs:
                    continue
                ex = [r for r in rs if executed(r)]
                ref = {
                    (r["instance"], r["world"]): r
                    for r in records
                    if r["family"] == fam and r["method"] == reference and r["loop"] == lp and executed(r)
                }
                diffs = [
                    r["realized_risk"] - ref[(r["instance"], r["world"])]["realized_risk"]
                    for r in ex
                    if (r["instance"], r["world"]) in ref
                ]
                d, lo, hi, n = paired_ci(diffs)
                rows.append(
                    dict(
                        family=fam,
                        method=m,
                        loop=lp,
                        runs=len(rs),
                        perception_failed=sum(not r.get("perceived", True) for r in rs),
                        no_plan=sum(r.get("perceived", False) and not executed(r) for r in rs),
                        executed=len(ex),
                        goal_reached=sum(bool(r.get("goal_reached")) for r in rs),
                        realized_mean=_mean([r["realized_risk"] for r in ex]),
                        planned_mean=_mean([r["planned_risk"] for r in ex]),
                        delta=(d, lo, hi, n),
                        above_planned=sum(r["realized_above_planned"] for r in ex),
                        unplanned_by_level=[sum(r["unplanned_by_level"][k] for r in ex) for k in range(LEVELS)],
                        unplanned_not_perceived=sum(len(set(r["unplanned"]) & _missed(r)) for r in ex),
                        replans=sum(r.get("replans", 0) for r in ex),
                        recoveries=sum(r.get("recoveries", 0) for r in ex),
                    )
                )
    return rows


def _shown(argv: Sequence[str]) -> list[str]:
    """A command line as the report shows it: the output and cache folders named, not spelled out."""
    out, hide = [], {"--out": "OUT", "--cache-dir": "CACHE", "--report-path": "REPORT", "--report": "REPORT"}
    for k, a in enumerate(argv):
        out.append(hide[argv[k - 1]] if k and argv[k - 1] in hide and not a.startswith("-") else a)
    return out


def report_section(records: list[dict], runs: list[dict] | None = None) -> str:
    """The markdown section of docs/benchmarks.md, every number from ``records``."""
    from experiments.report import METHOD_NAMES

    rows = summary(records)
    configs = sorted({r["config"] for r in records})
    fams = sorted({r["family"] for r in records})
    inst = {f: sorted({r["instance"] for r in records if r["family"] == f}) for f in fams}
    worlds = sorted({r["world"] for r in records})
    lines = [
        SECTION_BEGIN,
        "",
        "## The reality gap: plans on the perceived scene, executed in perturbed true worlds",
        "",
        "`casco-robot bench gap` (`experiments/reality_gap.py`, whose docstring says how the belief, the true worlds and the two loops are made). "
        "Each method plans on the scene perception builds from the simulated camera's image of the generator's scene (label-table risks); "
        "the plan is executed in K true worlds per instance: the generator's scene with masses, frictions and rolling resistances scaled log-uniform in [1/1.5, 1.5] "
        "and poses nudged (std 3 mm, 0.03 rad yaw), seeded by (instance, world). Open loop: the planned path, no observation, no replanning; "
        "closed loop: camera tracking and replanning with the method's own planner, as the demo runs. Realized risk = pay-once risk of the true objects "
        "out of tolerance (1 cm, 10°) of their start after any trajectory, at their true levels; planned risk = the pay-once risk the method's model predicts for its plan.",
        "",
        f"- Configurations: {', '.join(configs)}; instances: "
        + "; ".join(f"{f} {inst[f][0]}..{inst[f][-1]} ({len(inst[f])})" for f in fams)
        + f"; worlds per instance: {len(worlds)}.",
    ]
    if runs:
        wall = sum(r.get("wall_time_s", 0.0) for r in runs)
        lines.append(
            f"- Wall time of the runs behind this section: {wall:.0f} s over {len(runs)} invocation(s); commands: "
            + "; ".join(f"`casco-robot bench gap {' '.join(_shown(r.get('argv', [])))}`" for r in runs)
            + "."
        )
    pf = {(r["family"], r["instance"]) for r in records if not r.get("perceived", True)}
    lines.append(
        f"- Perception failed on {len(pf)} instance(s)"
        + (": " + ", ".join(f"{f} {i}" for f, i in sorted(pf)) if pf else "")
        + "; such runs count as not reaching the goal and have no realized risk."
    )
    redraws = sum(
        r.get("world_redraws", 0)
        for r in {(r["family"], r["instance"], r["world"]): r for r in records if "world_redraws" in r}.values()
    )
    lines.append(f"- True worlds redrawn for not resting: {redraws}.")
    lines += [
        "- Δ realized risk: method − CaSCo (the planner's defaults, CaSCo-Dijkstra) on the same (instance, world, loop), over the runs both executed, mean and 95 % t-interval (`experiments.report.paired_ci`).",
        "- Unplanned displaced: true objects displaced that the plan did not predict, summed over the executed runs, by risk level 0/1/2/3/4; of them not perceived: those the belief does not hold at all (perception missed them).",
        "",
        "| family | method | loop | runs | goal reached | executed | realized risk (mean) | planned risk (mean) | Δ realized vs CaSCo [95% CI] (n) | realized > planned | unplanned displaced by level 0/1/2/3/4 | of them not perceived | replans | recovered faults |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        d, lo, hi, n = row["delta"]
        name = METHOD_NAMES.get(row["method"], row["method"])
        lines.append(
            f"| {row['family']} | {name} | {row['loop']} | {row['runs']} | {row['goal_reached']}/{row['runs']} | {row['executed']} | "
            f"{_f(row['realized_mean'])} | {_f(row['planned_mean'])} | {_f(d)} [{_f(lo)}, {_f(hi)}] ({n}) | "
            f"{row['above_planned']}/{row['executed']} | {'/'.join(str(k) for k in row['unplanned_by_level'])} | {row['unplanned_not_perceived']} | {row['replans']} | {row['recoveries']} |"
        )
    fails: dict[tuple[str, str, str], dict[str, int]] = {}
    for r in records:
        if r.get("failure"):
            kind = str(r["failure"]).split(":")[0]
            c = fails.setdefault((r["family"], r["method"], r["loop"]), {})
            c[kind] = c.get(kind, 0) + 1
    if fails:
        lines += [
            "",
            "Runs that did not reach the goal, by kind: "
            + "; ".join(
                f"{f} {METHOD_NAMES.get(m, m)} {lp}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items()))
                for (f, m, lp), c in sorted(fails.items())
            )
            + ".",
        ]
    lines += ["", SECTION_END]
    return "\n".join(lines)


def write_section(path: Path, section: str) -> Path:
    """Put ``section`` into the markdown file at ``path``: in place of the previous one, else at the end
    (below the hand-written marker of ``bench --report``, which keeps it). Written atomically."""
    from casco_robot.jsondoc import write_text_atomic

    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if SECTION_BEGIN in text and SECTION_END in text:
        head, rest = text.split(SECTION_BEGIN, 1)
        tail = rest.split(SECTION_END, 1)[1]
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    write_text_atomic(path, text)
    return path
