"""Benchmark of the CaSCo search variants: planning time, distinct states, rollouts per variant.

    python -m experiments.bench_search [--instances 200] [--static 50] [--variants zero,mcr,...]
                                       [--batch 1] [--delay 0.0] [--simple] [--risk-only]
    python -m experiments.bench_search --instances 0 --static 0 --mujoco tabletop,shelf --seeds 0-5
                                       [--budget 300] [--workers 1] [--nodes 1200] [--cache-dir DIR]

The suite is a list of *problems* (dicts with graph, model, risks, start, goal, x0, name), so
any transition model can be benchmarked: today the seeded synthetic worlds, later MuJoCo
scenes through :func:`run_suite` with problems built from a roadmap and the rollout model.
``--delay`` makes every transition cost real seconds (a stand-in for physics), which shows
how planning time follows rollouts when simulation dominates.

``--mujoco`` runs the planner's problem on benchmark instances (``--seeds`` = instance indices of
:mod:`experiments.instances`; roadmap cached in
``--cache-dir``, union of the K routes, simple paths, risk-only stopping unless overridden)
with a fresh transition model per (scene, variant), so every variant pays its own edge
preparation and certain labels; time is ``Planner.plan`` wall time (roadmap loading excluded).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np

from casco_robot.instances import benchmark_instance
from planning.heuristics import HEURISTICS
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.roadmap import RoadmapParams
from planning.rollout import RolloutOptions
from planning.search import SearchOptions, SearchResult, casco_search
from planning.synthetic import DelayedModel, make_instance
from risk.levels import RiskWeights
from risk.report import risks_vector


def synthetic_problems(
    dynamic: int,
    static: int,
    seed0: int = 0,
    delay: float = 0.0,
    vertices: tuple[int, int] = (8, 14),
    objects: tuple[int, int] = (3, 6),
) -> list[dict]:
    """Seeded synthetic problems: ``dynamic`` arrangement-dependent worlds, ``static`` static ones."""
    out = []
    for k in range(dynamic + static):
        is_static = k >= dynamic
        seed = seed0 + (k if not is_static else 100_000 + k - dynamic)
        inst = make_instance(
            seed, static=is_static, memoize=False, vertices=vertices, objects=objects
        )  # each variant pays its own rollouts
        p = inst.problem()
        if delay > 0:
            p["model"] = DelayedModel(p["model"], delay)
        p["name"] = f"synthetic-{'static' if is_static else 'dynamic'}-{seed}"
        out.append(p)
    return out


def _row(name: str, res: SearchResult, wall: float) -> dict:
    st = res.stats
    return dict(
        name=name,
        status=res.status,
        cost=res.cost,
        time_s=wall,
        search_s=st.search_time_s,
        sim_s=st.simulation_time_s,
        heur_s=st.heuristic_time_s,
        states=st.distinct_states,
        rollouts=st.rollouts,
        shortcuts=st.shortcuts,
        evaluations=st.evaluations,
    )


def run_suite(
    problems: Iterable[dict],
    variants: Sequence[str],
    *,
    batch_size: int = 1,
    time_budget_s: float | None = None,
    simple_paths: bool = False,
    length_optimal: bool = True,
) -> dict[str, list[dict]]:
    """Run every variant on every problem; one row of numbers per (variant, problem)."""
    rows: dict[str, list[dict]] = {v: [] for v in variants}
    for p in problems:
        args = {k: p[k] for k in ("graph", "model", "risks", "start", "goal", "x0")}
        for v in variants:
            t = time.perf_counter()
            res = casco_search(
                **args,
                paid=p.get("paid", 0),
                options=SearchOptions(
                    heuristic=v,
                    batch_size=batch_size,
                    time_budget_s=time_budget_s,
                    simple_paths=simple_paths,
                    length_optimal=length_optimal,
                ),
            )
            rows[v].append(_row(p.get("name", ""), res, time.perf_counter() - t))
    return rows


def run_mujoco(
    family: str,
    seeds: Sequence[int],
    variants: Sequence[str],
    *,
    batch_size: int = 1,
    time_budget_s: float | None = 300.0,
    workers: int = 1,
    n_nodes: int | None = None,
    cache_dir: str | None = ".casco-cache",
    simple_paths: bool = True,
    length_optimal: bool = False,
    log: Callable[..., None] = print,
) -> dict[str, list[dict]]:
    """The planner on benchmark instances ``seeds`` of ``family`` (tabletop | shelf), every variant with a fresh model."""
    if family not in ("tabletop", "shelf"):
        raise SystemExit(f"unknown MuJoCo family {family!r} (tabletop, shelf)")
    make = lambda i: benchmark_instance(family, i)  # noqa: E731
    weights = RiskWeights()
    rows: dict[str, list[dict]] = {v: [] for v in variants}
    for seed in seeds:
        scene = make(seed)
        risks = risks_vector(scene, weights)
        params = RoadmapParams() if n_nodes is None else RoadmapParams(n_nodes=n_nodes)
        opts = PlannerOptions(roadmap=params, rollout=RolloutOptions(workers=workers), cache_dir=cache_dir)
        roadmap = None
        for v in variants:
            with Planner(scene, risks, opts, roadmap=roadmap) as planner:
                roadmap = planner.roadmap
                search = planner_search_options(
                    heuristic=v,
                    batch_size=batch_size,
                    time_budget_s=time_budget_s,
                    simple_paths=simple_paths,
                    length_optimal=length_optimal,
                )
                t = time.perf_counter()
                res = planner.plan(search).search
                row = _row(f"{family}-{seed}", res, time.perf_counter() - t)
            rows[v].append(row)
            log(
                f"  {row['name']:<12} {v:<9} {row['status']:<8} cost {row['cost']:<6} {row['time_s']:7.2f} s "
                f"rollouts {row['rollouts']:4d} shortcuts {row['shortcuts']:4d} states {row['states']:5d}"
            )
    return rows


def summarize(rows: dict[str, list[dict]]) -> str:
    """A table of medians (and totals) per variant, plus a check that all variants agree on the cost."""
    head = (
        f"{'variant':<10}{'solved':>8}{'t_med ms':>10}{'search ms':>10}{'heur ms':>9}{'states':>8}"
        f"{'rollouts':>9}{'shortcut':>9}{'eval sum':>10}{'t sum s':>9}"
    )
    lines = [head, "-" * len(head)]
    for v, rs in rows.items():
        med = lambda key: statistics.median(r[key] for r in rs)  # noqa: B023, E731
        solved = sum(r["status"] == "optimal" and np.isfinite(r["cost"]) for r in rs)
        lines.append(
            f"{v:<10}{solved:>8}{1e3 * med('time_s'):>10.1f}{1e3 * med('search_s'):>10.2f}"
            f"{1e3 * med('heur_s'):>9.2f}{med('states'):>8.1f}{med('rollouts'):>9.1f}{med('shortcuts'):>9.1f}"
            f"{sum(r['evaluations'] for r in rs):>10d}{sum(r['time_s'] for r in rs):>9.2f}"
        )
    names = list(rows)
    disagree = sum(len({rows[v][i]["cost"] for v in names}) > 1 for i in range(len(rows[names[0]])))
    lines.append(f"problems: {len(rows[names[0]])}; problems where variants disagree on the cost: {disagree}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_search", description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=200, help="dynamic synthetic instances")
    ap.add_argument("--static", type=int, default=50, help="static synthetic instances")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--variants", default=",".join(HEURISTICS), help=f"comma list of {HEURISTICS}")
    ap.add_argument("--batch", type=int, default=1, help="pending transitions per simulate_batch call")
    ap.add_argument("--delay", type=float, default=0.0, help="seconds each transition costs (real sleep)")
    ap.add_argument("--vertices", default="8,14", help="roadmap size range lo,hi")
    ap.add_argument("--objects", default="3,6", help="object count range lo,hi")
    ap.add_argument("--budget", type=float, default=None, help="time budget per search (s; MuJoCo default 300)")
    ap.add_argument("--simple", action="store_true", help="synthetic: simple paths only (the planner's problem)")
    ap.add_argument("--risk-only", action="store_true", help="synthetic: stop on risk alone (length_optimal=False)")
    ap.add_argument("--mujoco", default="", help="comma list of MuJoCo families (tabletop, shelf)")
    ap.add_argument("--seeds", default="0-5", help="MuJoCo seeds: 'a-b' or a comma list")
    ap.add_argument("--workers", type=int, default=1, help="MuJoCo: rollout processes (use with --batch > 1)")
    ap.add_argument("--nodes", type=int, default=None, help="MuJoCo: roadmap nodes (default: the roadmap's 1200)")
    ap.add_argument("--cache-dir", default=".casco-cache", help="MuJoCo: roadmap cache directory")
    ap.add_argument("--walks", action="store_true", help="MuJoCo: allow revisits (default simple paths)")
    ap.add_argument("--length-optimal", action="store_true", help="MuJoCo: lexicographic (risk, length) stopping")
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]

    def rng_pair(text: str) -> tuple[int, int]:
        vals = [int(t) for t in text.split(",")]
        return vals[0], vals[1]

    problems = synthetic_problems(
        args.instances, args.static, args.seed0, args.delay, rng_pair(args.vertices), rng_pair(args.objects)
    )
    parts = {"dynamic": problems[: args.instances], "static": problems[args.instances :]}
    rows = {
        label: run_suite(
            subset,
            variants,
            batch_size=args.batch,
            time_budget_s=args.budget,
            simple_paths=args.simple,
            length_optimal=not args.risk_only,
        )
        for label, subset in parts.items()
        if subset
    }
    if rows:
        rows["all"] = {v: [r for part in rows.values() for r in part[v]] for v in variants}
    mode = f"batch {args.batch}, {'simple paths' if args.simple else 'walks'}, {'risk-only' if args.risk_only else 'lexicographic'}"
    for label, table in rows.items():
        print(f"\n== synthetic {label} ({mode}, delay {args.delay} s) ==")
        print(summarize(table))
    if args.mujoco:
        if "-" in args.seeds:
            lo, hi = (int(t) for t in args.seeds.split("-"))
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(t) for t in args.seeds.split(",")]
        for family in [f.strip() for f in args.mujoco.split(",") if f.strip()]:
            print(f"\n== MuJoCo {family} seeds {seeds} (batch {args.batch}, workers {args.workers}) ==", flush=True)
            table = run_mujoco(
                family,
                seeds,
                variants,
                batch_size=args.batch,
                time_budget_s=300.0 if args.budget is None else args.budget,
                workers=args.workers,
                n_nodes=args.nodes,
                cache_dir=args.cache_dir,
                simple_paths=not args.walks,
                length_optimal=args.length_optimal,
            )
            print(summarize(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
