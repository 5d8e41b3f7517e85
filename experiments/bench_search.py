"""Benchmark of the CaSCo search variants: planning time, distinct states, rollouts per variant.

    python -m experiments.bench_search [--instances 200] [--static 50] [--variants zero,mcr,...]
                                       [--batch 1] [--delay 0.0]

The suite is a list of *problems* (dicts with graph, model, risks, start, goal, x0, name), so
any transition model can be benchmarked: today the seeded synthetic worlds, later MuJoCo
scenes through :func:`run_suite` with problems built from a roadmap and the rollout model.
``--delay`` makes every transition cost real seconds (a stand-in for physics), which shows
how planning time follows rollouts when simulation dominates.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Iterable, Sequence

import numpy as np

from planning.heuristics import HEURISTICS
from planning.search import SearchOptions, casco_search
from planning.synthetic import DelayedModel, make_instance


def synthetic_problems(dynamic: int, static: int, seed0: int = 0, delay: float = 0.0,
                       vertices: tuple[int, int] = (8, 14), objects: tuple[int, int] = (3, 6)) -> list[dict]:
    """Seeded synthetic problems: ``dynamic`` arrangement-dependent worlds, ``static`` static ones."""
    out = []
    for k in range(dynamic + static):
        is_static = k >= dynamic
        seed = seed0 + (k if not is_static else 100_000 + k - dynamic)
        inst = make_instance(seed, static=is_static, memoize=False, vertices=vertices, objects=objects)  # each variant pays its own rollouts
        p = inst.problem()
        if delay > 0:
            p["model"] = DelayedModel(p["model"], delay)
        p["name"] = f"synthetic-{'static' if is_static else 'dynamic'}-{seed}"
        out.append(p)
    return out


def run_suite(problems: Iterable[dict], variants: Sequence[str], *, batch_size: int = 1,
              time_budget_s: float | None = None) -> dict[str, list[dict]]:
    """Run every variant on every problem; one row of numbers per (variant, problem)."""
    rows: dict[str, list[dict]] = {v: [] for v in variants}
    for p in problems:
        args = {k: p[k] for k in ("graph", "model", "risks", "start", "goal", "x0")}
        for v in variants:
            t = time.perf_counter()
            res = casco_search(**args, paid=p.get("paid", 0),
                               options=SearchOptions(heuristic=v, batch_size=batch_size, time_budget_s=time_budget_s))
            wall = time.perf_counter() - t
            st = res.stats
            rows[v].append(dict(name=p.get("name", ""), status=res.status, cost=res.cost, time_s=wall,
                                search_s=st.search_time_s, sim_s=st.simulation_time_s, heur_s=st.heuristic_time_s,
                                states=st.distinct_states, rollouts=st.rollouts, shortcuts=st.shortcuts,
                                evaluations=st.evaluations))
    return rows


def summarize(rows: dict[str, list[dict]]) -> str:
    """A table of medians (and totals) per variant, plus a check that all variants agree on the cost."""
    head = (f"{'variant':<10}{'solved':>8}{'t_med ms':>10}{'search ms':>10}{'heur ms':>9}{'states':>8}"
            f"{'rollouts':>9}{'shortcut':>9}{'eval sum':>10}{'t sum s':>9}")
    lines = [head, "-" * len(head)]
    for v, rs in rows.items():
        med = lambda key: statistics.median(r[key] for r in rs)  # noqa: E731
        solved = sum(r["status"] == "optimal" and np.isfinite(r["cost"]) for r in rs)
        lines.append(f"{v:<10}{solved:>8}{1e3 * med('time_s'):>10.2f}{1e3 * med('search_s'):>10.2f}"
                     f"{1e3 * med('heur_s'):>9.2f}{med('states'):>8.1f}{med('rollouts'):>9.1f}{med('shortcuts'):>9.1f}"
                     f"{sum(r['evaluations'] for r in rs):>10d}{sum(r['time_s'] for r in rs):>9.2f}")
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
    ap.add_argument("--budget", type=float, default=None, help="time budget per search (s)")
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    rng_pair = lambda text: tuple(int(t) for t in text.split(","))  # noqa: E731
    problems = synthetic_problems(args.instances, args.static, args.seed0, args.delay,
                                  rng_pair(args.vertices), rng_pair(args.objects))
    parts = {"dynamic": problems[:args.instances], "static": problems[args.instances:]}
    rows = {label: run_suite(subset, variants, batch_size=args.batch, time_budget_s=args.budget)
            for label, subset in parts.items() if subset}
    rows["all"] = {v: [r for part in rows.values() for r in part[v]] for v in variants}
    for label, table in rows.items():
        print(f"\n== synthetic {label} (batch {args.batch}, delay {args.delay} s) ==")
        print(summarize(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
