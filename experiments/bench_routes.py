"""Route choice on unfiltered layouts: does the planner's graph offer CaSCo real alternatives?

One command (issue #15's must-show)::

    python -m experiments.bench_routes --family tabletop shelf            # tabletop 0-41, shelf 0-20
    python -m experiments.bench_routes --smoke                             # 2 layouts per family

Every layout seed of the current generator is used, none selected by any method. Per layout,
with the planner's defaults (``PlannerOptions()``: roadmap, goal region, routes, search):

- the roadmap is built (or read from the cache) and its build time recorded apart;
- each of the K routes of the searched graph is replayed on its own from the initial scene
  ("replay-successful routes");
- the default planner plans (fresh transition model, time budget as configured) and its path
  is replayed: success = the replay reaches the goal with no failure; a budget stop with a
  route is evaluated on that route and counted;
- Direct-Only Dynamic plans on a fresh transition model of the same graph and is replayed, so
  the two paths and their realized risks can be compared pairwise.

Records go to a JSON-lines file (resumable: layouts already recorded are skipped), the summary
is printed and written as markdown (default docs/routes.md).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.scenarios import FAMILIES
from casco_robot.scene import Scene
from experiments.replay import ReplayResult, replay_path
from experiments.report import paired_ci
from planning.baselines import run_method
from planning.planner import Planner, PlannerOptions
from risk.report import risks_vector

DEFAULT_SEEDS = {"tabletop": range(0, 42), "shelf": range(0, 21)}
SMOKE_SEEDS = {"tabletop": range(0, 2), "shelf": range(0, 2)}


def _replay(scene: Scene, planner: Planner, path: Sequence[int], risks: np.ndarray) -> ReplayResult:
    return replay_path(
        scene,
        planner.roadmap.configs,
        list(path),
        risks,
        goals=[int(g) for g in planner.roadmap.goals],
        options=planner.options.rollout,
    )


def evaluate_layout(
    family: str,
    seed: int,
    budget_s: float | None = None,
    cache_dir: str | None = ".casco-cache",
    route_replays: bool = True,
    roadmap: dict | None = None,
    graph: str | None = None,
    plan: bool = True,
) -> dict:
    """Plan layout ``seed`` of ``family`` with the planner's defaults and Direct-Only Dynamic; replay everything.

    ``roadmap`` overrides RoadmapParams fields and ``graph`` the searched graph (for measuring
    alternatives to the defaults); ``plan=False`` only builds and replays the routes."""
    from dataclasses import replace

    scene = FAMILIES[family](seed)
    risks = risks_vector(scene)
    rec = dict(family=family, seed=int(seed), n_objects=len(scene.objects))
    options = PlannerOptions(cache_dir=cache_dir)
    if budget_s is not None:
        options.search = replace(options.search, time_budget_s=float(budget_s))
    options.roadmap.workers = 1  # timings "alone": one process
    if roadmap:
        options.roadmap = replace(options.roadmap, **roadmap)
        rec["roadmap_overrides"] = dict(roadmap)
    if graph:
        options.graph = graph
    rec["budget_s"] = options.search.time_budget_s
    rec["graph"] = options.graph
    t0 = time.perf_counter()
    try:
        planner = Planner(scene, risks, options)
    except CascoError as e:
        return rec | dict(
            setup_error=f"{type(e).__name__}: {e}",
            success=False,
            status="setup error",
            setup_time_s=time.perf_counter() - t0,
        )
    rec["setup_time_s"] = time.perf_counter() - t0
    rm = planner.roadmap
    rec["roadmap_build_s"] = float(rm.stats.get("time_total", float("nan")))
    rec["roadmap_stats"] = {k: v for k, v in rm.stats.items()}
    rec["n_goals"] = int(len(rm.goals))
    rec["n_routes"] = len(rm.routes)
    rec["graph_vertices"] = int(sum(1 for ws in planner.graph.neighbors if ws))
    rec["graph_edges"] = int(sum(len(ws) for ws in planner.graph.neighbors) // 2)
    try:
        if route_replays:
            ok: list[dict[str, Any]] = []
            for r in rm.routes:
                rep = _replay(scene, planner, r, risks)
                ok.append(dict(success=bool(rep.success), failure=rep.failure, risk=rep.realized_risk))
            rec["routes"] = ok
            rec["routes_ok"] = int(sum(o["success"] for o in ok))
        if not plan:
            return rec
        planner.fresh_model()
        t = time.perf_counter()
        res = planner.plan().search
        rec["planning_time_s"] = time.perf_counter() - t
        st = res.stats
        rec["time_parts"] = dict(
            simulation_s=float(st.simulation_time_s),
            heuristic_s=float(st.heuristic_time_s),
            search_s=float(st.search_time_s),
            prepare_s=float(st.prepare_time_s),
            first_simulation_s=st.first_simulation_s,
            certain_labels=int(st.certain_labels),
            certain_skipped=bool(st.certain_skipped),
        )
        rec |= dict(
            status=res.status,
            path=[int(v) for v in res.path],
            planned_risk=float(res.cost) if np.isfinite(res.cost) else None,
            rollouts=int(st.rollouts),
            states=int(st.distinct_states),
        )
        rep = _replay(scene, planner, res.path, risks)
        rec |= dict(success=bool(rep.success), failure=rep.failure, realized_risk=rep.realized_risk)
        planner.fresh_model()
        d = run_method(planner, "direct_only_dynamic")
        rep_d = _replay(scene, planner, d.path, risks)
        rec["dod"] = dict(
            status=d.status,
            path=[int(v) for v in d.path],
            planning_time_s=d.planning_time_s,
            success=bool(rep_d.success),
            failure=rep_d.failure,
            realized_risk=rep_d.realized_risk,
        )
    finally:
        planner.close()
    return rec


def _median(xs: Iterable[float | None]) -> float:
    vals = [x for x in xs if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.median(vals)) if vals else float("nan")


def summarize(records: list[dict]) -> tuple[str, dict]:
    """The must-show figures per family, as markdown and as a dict."""
    lines, figures = [], {}
    for fam in sorted(
        {r["family"] for r in records},
        key=lambda f: ("tabletop", "shelf").index(f) if f in ("tabletop", "shelf") else 9,
    ):
        rs = sorted((r for r in records if r["family"] == fam), key=lambda r: r["seed"])
        n = len(rs)
        ok = sum(bool(r.get("success")) for r in rs)
        budget = sum(r.get("status") == "budget" for r in rs)
        budget_ok = sum(r.get("status") == "budget" and bool(r.get("success")) for r in rs)
        nopath = sum(r.get("status") == "no path" for r in rs)
        setup_err = sum(r.get("status") == "setup error" for r in rs)
        fails: dict[str, int] = {}
        for r in rs:
            if not r.get("success") and r.get("failure"):
                fails[r["failure"]] = fails.get(r["failure"], 0) + 1
        routes_ok = [r["routes_ok"] for r in rs if "routes_ok" in r]
        t_plan = [r.get("planning_time_s") for r in rs]
        t_build = [r.get("roadmap_build_s") for r in rs]
        both = [r for r in rs if r.get("success") and r.get("dod", {}).get("success")]
        found_both = [r for r in rs if r.get("path") and r.get("dod", {}).get("path")]
        differ = sum(r["path"] != r["dod"]["path"] for r in found_both)
        diffs = [r["dod"]["realized_risk"] - r["realized_risk"] for r in both]
        m, lo, hi, k = paired_ci(diffs)
        found = [r for r in rs if r.get("path")]
        agree = sum(
            r.get("planned_risk") is not None
            and r.get("realized_risk") is not None
            and abs(r["planned_risk"] - r["realized_risk"]) < 1e-9
            for r in found
        )
        tp = [r.get("time_parts", {}) for r in rs if r.get("time_parts")]
        time_split = dict(
            rollouts=_median([r.get("rollouts") for r in rs if "rollouts" in r]),
            simulation_s=_median([t.get("simulation_s") for t in tp]),
            search_s=_median([t.get("search_s") for t in tp]),
            prepare_s=_median([t.get("prepare_s") for t in tp]),
            first_simulation_s=_median([t.get("first_simulation_s") for t in tp]),
            certain_labels=_median([t.get("certain_labels") for t in tp]),
            graph_edges=_median([r.get("graph_edges") for r in rs if "graph_edges" in r]),
        )
        f = dict(
            time_split=time_split,
            prediction_agrees=agree,
            paths_found=len(found),
            layouts=n,
            success=ok,
            budget_stops=budget,
            budget_stops_success=budget_ok,
            no_path=nopath,
            setup_errors=setup_err,
            failures=fails,
            routes_ok_median=_median(routes_ok),
            routes_ok_min=min(routes_ok) if routes_ok else None,
            planning_time_median_s=_median(t_plan),
            planning_time_max_s=max((x for x in t_plan if x is not None), default=float("nan")),
            roadmap_build_median_s=_median(t_build),
            paths_differ=differ,
            both_found=len(found_both),
            risk_diff_mean=m,
            risk_diff_lo=lo,
            risk_diff_hi=hi,
            risk_diff_n=k,
            casco_risk_median=_median([r["realized_risk"] for r in both]),
            dod_risk_median=_median([r["dod"]["realized_risk"] for r in both]),
        )
        figures[fam] = f
        seeds = f"{rs[0]['seed']}-{rs[-1]['seed']}" if rs else "-"
        lines += [
            f"### {fam} (layout seeds {seeds}, {n} layouts, unfiltered)",
            "",
            f"- planner defaults reach the goal in replay: **{ok}/{n} ({100.0 * ok / max(n, 1):.0f}%)**; budget stops: {budget} ({budget_ok} of them replay-successful); "
            f"no path: {nopath}; setup errors: {setup_err}; failures: {fails or 'none'}",
            f"- planned risk = realized risk in the fresh replay on {agree} of the {len(found)} paths the defaults returned",
            f"- replay-successful routes per layout in the searched graph: median **{f['routes_ok_median']:g}** (min {f['routes_ok_min']}) of K",
            f"- planning time of the defaults: median **{f['planning_time_median_s']:.2f} s** (max {f['planning_time_max_s']:.1f} s); roadmap build apart: median {f['roadmap_build_median_s']:.1f} s",
            f"- where the planning time goes (medians): {time_split['rollouts']:g} rollouts, simulation {time_split['simulation_s']:.2f} s, search bookkeeping "
            f"{time_split['search_s']:.2f} s of which up-front preparation {time_split['prepare_s']:.2f} s ({time_split['certain_labels']:g} certain labels on a "
            f"{time_split['graph_edges']:g}-edge graph); first rollout after {time_split['first_simulation_s']:.2f} s",
            f"- CaSCo vs Direct-Only Dynamic: paths differ on **{differ} of {len(found_both)}** layouts where both return one; realized risk DOD - CaSCo on the {k} where both replay "
            f"successfully: mean **{m:.2f}**, 95% CI [{lo:.2f}, {hi:.2f}] (medians CaSCo {f['casco_risk_median']:g}, DOD {f['dod_risk_median']:g})",
            "",
        ]
    return "\n".join(lines), figures


def setting_text() -> str:
    """The defaults the records were planned with (read from the code, so the page stays true)."""
    o = PlannerOptions()
    r, g, s = o.roadmap, o.roadmap.goals, o.search
    return (
        f"Setting (the planner's defaults): graph = {o.graph}; N = {r.n_nodes}, K = {r.n_routes} routes (edge penalty {r.route_penalty}, "
        f"corridor penalty {r.corridor_penalty} within {r.corridor_radius} m of earlier routes' TCP paths); samples: {r.side_fraction:.0%} side-entry "
        f"(task space + IK), {r.focus_fraction:.0%} clutter box, {r.goal_fraction:.0%} around the goals, the rest uniform; goal region: up to "
        f"{g.max_solutions} pre-grasps over approach yaws {[round(y, 2) for y in g.yaw_offsets]} rad, each entered through an approach chain of "
        f"{r.approach_steps} steps {r.approach_distance} m back along its axis; search: {s.heuristic} bound (prepared only up to "
        f"{s.certain_edge_limit} edges), simple paths, {s.time_budget_s:g} s budget. Rollout: today's transition model.\n"
    )


def per_layout_table(records: list[dict]) -> str:
    rows = [
        "| family | seed | status | replay | routes ok / K | goals | plan s | build s | risk CaSCo | risk DOD | paths differ |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(records, key=lambda r: (r["family"], r["seed"])):
        d = r.get("dod", {})
        rows.append(
            f"| {r['family']} | {r['seed']} | {r.get('status')} | {'ok' if r.get('success') else r.get('failure') or r.get('setup_error', '-')} | "
            f"{r.get('routes_ok', '-')} / {r.get('n_routes', '-')} | {r.get('n_goals', '-')} | {r.get('planning_time_s', float('nan')):.2f} | {r.get('roadmap_build_s', float('nan')):.1f} | "
            f"{r.get('realized_risk', '-')} | {d.get('realized_risk', '-')} | {'yes' if r.get('path') and d.get('path') and r['path'] != d['path'] else 'no'} |"
        )
    return "\n".join(rows)


def plot(records: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = [f for f in ("tabletop", "shelf") if any(r["family"] == f for r in records)]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for fam in fams:
        rs = [r for r in records if r["family"] == fam and "routes_ok" in r]
        axes[0].hist(
            [r["routes_ok"] for r in rs],
            bins=np.arange(0, max([r.get("n_routes", 15) for r in rs] + [15]) + 2) - 0.5,
            alpha=0.6,
            label=fam,
        )
        ts = sorted(
            r["planning_time_s"] for r in records if r["family"] == fam and r.get("planning_time_s") is not None
        )
        axes[1].plot(ts, np.arange(1, len(ts) + 1) / max(len(ts), 1), label=fam)
    axes[0].set_xlabel("replay-successful routes per layout")
    axes[0].set_ylabel("layouts")
    axes[1].set_xscale("log")
    axes[1].set_xlabel("planning time of the defaults (s)")
    axes[1].set_ylabel("share of layouts")
    for a in axes:
        a.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


WHOLE_ROADMAP = (
    '\n## Whole roadmap (`PlannerOptions(graph="roadmap")`)\n\n'
    "Searched from the routes-union optimum as its incumbent, with the per-edge lazy certain bound; "
    "measured on benchmark instances by `python -m experiments.bench_roadmap_search`: "
    "[roadmap-search.md](roadmap-search.md).\n"
)


def _parse_seeds(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_routes", description=__doc__.split("\n")[0])
    ap.add_argument("--family", nargs="+", default=["tabletop", "shelf"], choices=["tabletop", "shelf"])
    ap.add_argument(
        "--seeds", type=str, default=None, help="layout seeds, e.g. 0-9,12 (default: tabletop 0-41, shelf 0-20)"
    )
    ap.add_argument(
        "--smoke",
        action="store_true",
        help="two layouts per family, 60 s budget, markdown to a scratch file only if --out is given",
    )
    ap.add_argument("--budget", type=float, default=None, help="search time budget (s); default: the planner's")
    ap.add_argument(
        "--results", type=str, default="docs/bench-results/routes.jsonl", help="JSON-lines records (resumable)"
    )
    ap.add_argument("--out", type=str, default=None, help="markdown summary (default docs/routes.md; smoke: none)")
    ap.add_argument("--cache-dir", type=str, default=".casco-cache")
    ap.add_argument("--no-route-replays", action="store_true")
    ap.add_argument("--routes-only", action="store_true", help="build and replay the routes, do not plan")
    ap.add_argument(
        "--summary-only", action="store_true", help="run nothing: summarize the layouts already recorded in --results"
    )
    ap.add_argument(
        "--graph", choices=["routes", "roadmap"], default=None, help="searched graph (default: the planner's)"
    )
    ap.add_argument(
        "--roadmap",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="RoadmapParams overrides, e.g. n_routes=30 side_fraction=0.3",
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    a = ap.parse_args(argv)
    budget = a.budget if a.budget is not None else (60.0 if a.smoke else None)
    results = Path(
        a.results if not a.smoke or a.results != ap.get_default("results") else "docs/bench-results/routes-smoke.jsonl"
    )
    out = Path(a.out) if a.out else (None if a.smoke else Path("docs/routes.md"))
    results.parent.mkdir(parents=True, exist_ok=True)
    overrides = {}
    for kv in a.roadmap:
        k, _, v = kv.partition("=")
        try:
            overrides[k] = json.loads(v)
        except json.JSONDecodeError:
            ap.error(f"--roadmap {kv}: the value is not a number or JSON literal")
    done = _recorded(results)
    t0 = time.perf_counter()
    _run_layouts(a, budget, overrides, results, done)
    wanted = {
        (fam, s)
        for fam in a.family
        for s in (_parse_seeds(a.seeds) if a.seeds else (SMOKE_SEEDS if a.smoke else DEFAULT_SEEDS)[fam])
    }
    records = [r for k, r in done.items() if k in wanted]
    missing = sorted(wanted - set(done))
    if missing:
        print(f"not run: {len(missing)} layouts: " + ", ".join(f"{f} {s}" for f, s in missing))
    text, figures = summarize(records)
    print(text)
    print(f"wall time {time.perf_counter() - t0:.0f} s")
    if out is not None:
        _write_summary(a, out, records, text, missing)
    return 0


def _recorded(results: Path) -> dict[tuple[str, int], dict]:
    """The layouts already recorded in ``results``, by (family, seed)."""
    done: dict[tuple[str, int], dict] = {}
    if results.exists():
        for line in results.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by an interruption
            done[(r["family"], r["seed"])] = r
    return done


def _run_layouts(
    a: argparse.Namespace, budget: float | None, overrides: dict, results: Path, done: dict[tuple[str, int], dict]
) -> None:
    """Evaluate every requested layout not yet in ``done``, appending each record to ``results`` and ``done``."""
    for fam in a.family:
        seeds = _parse_seeds(a.seeds) if a.seeds else list((SMOKE_SEEDS if a.smoke else DEFAULT_SEEDS)[fam])
        for s in seeds:
            if (fam, s) in done or a.summary_only:
                continue
            r = evaluate_layout(
                fam,
                s,
                budget,
                a.cache_dir,
                route_replays=not a.no_route_replays,
                roadmap=overrides,
                graph=a.graph,
                plan=not a.routes_only,
            )
            done[(fam, s)] = r
            with open(results, "a") as f:
                f.write(json.dumps(r, default=float) + "\n")
            print(
                f"{fam} {s}: {r.get('status')} success={r.get('success')} routes_ok={r.get('routes_ok')}/{r.get('n_routes')} "
                f"plan={r.get('planning_time_s', float('nan')):.2f}s build={r.get('roadmap_build_s', float('nan')):.1f}s "
                f"risk={r.get('realized_risk')} dod={r.get('dod', {}).get('realized_risk')}",
                flush=True,
            )


def _write_summary(
    a: argparse.Namespace, out: Path, records: list[dict], text: str, missing: list[tuple[str, int]]
) -> None:
    """The markdown summary at ``out`` and its figure beside it."""
    fig = out.with_suffix(".png")
    plot(records, fig)
    out.write_text(
        "# Route choice (issue #15): unfiltered layouts, planner defaults\n\n"
        "Produced by `python -m experiments.bench_routes --family "
        + " ".join(a.family)
        + (f" --seeds {a.seeds}" if a.seeds else "")
        + (" --smoke" if a.smoke else "")
        + "`.\n\n"
        + setting_text()
        + "\n"
        + text
        + (
            f"\nNot run (out of time): {len(missing)} layouts: " + ", ".join(f"{f} {s}" for f, s in missing) + "\n"
            if missing
            else ""
        )
        + f"\n![routes]({fig.name})\n\n## Per layout\n\n"
        + per_layout_table(records)
        + "\n"
        + WHOLE_ROADMAP
    )
    print(f"wrote {out} and {fig}")


if __name__ == "__main__":
    raise SystemExit(main())
