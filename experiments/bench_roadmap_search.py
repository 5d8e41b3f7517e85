"""The whole-roadmap search (``PlannerOptions(graph="roadmap")``) on benchmark instances.

One command (issue #15's last build item)::

    python -m experiments.bench_roadmap_search --family tabletop shelf --instances 0-4
    python -m experiments.bench_roadmap_search --smoke                 # instance 0 of each family, 20 s budget

Per instance (``experiments/instances.json``), with the planner's defaults except ``graph``: the
routes union is searched first (its optimum seeds the whole-roadmap search, ``seed_from_routes``),
then the whole roadmap from that incumbent, both on one transition model and one time budget.
Printed and recorded per instance: the routes-union optimum (status, risk, time), the roadmap
search's status, risk (vs the routes-union optimum), rollouts, total time, time to its first
rollout and to its first route, and its lower bound at the stop. ``--no-seed`` runs the roadmap
search alone (what ``graph="roadmap"`` did before the seed). Records: a JSON-lines file.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from casco_robot.instances import benchmark_instance
from experiments.instances import parse_instances
from planning.planner import Planner, PlannerOptions
from risk.report import risks_vector


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def run_instance(family: str, instance: int, budget_s: float | None, seed: bool, cache_dir: str | None) -> dict:
    """Plan one benchmark instance on the whole roadmap; the record of what it returned and where the time went."""
    scene = benchmark_instance(family, instance)
    risks = risks_vector(scene)
    options = PlannerOptions(graph="roadmap", seed_from_routes=seed, cache_dir=cache_dir)
    if budget_s is not None:
        options.search = replace(options.search, time_budget_s=float(budget_s))
    rec = dict(family=family, instance=int(instance), seeded=bool(seed), budget_s=options.search.time_budget_s)
    with Planner(scene, risks, options) as planner:
        rec["graph_edges"] = int(sum(len(ws) for ws in planner.graph.neighbors) // 2)
        t = time.perf_counter()
        plan = planner.plan()
        rec["time_s"] = time.perf_counter() - t
        res, st = plan.search, plan.search.stats
        seed_time = plan.seed.stats.total_time_s if plan.seed is not None else 0.0
        if plan.seed is not None:
            rec["routes"] = dict(
                status=plan.seed.status,
                risk=_finite(plan.seed.cost),
                time_s=float(plan.seed.stats.total_time_s),
                rollouts=int(plan.seed.stats.rollouts),
                first_simulation_s=plan.seed.stats.first_simulation_s,
            )
        rec |= dict(
            status=res.status,
            risk=_finite(res.cost),
            improved=bool(plan.seed is not None and res.found and res.cost < plan.seed.cost),
            rollouts=int(st.rollouts) + (plan.seed.stats.rollouts if plan.seed is not None else 0),
            roadmap_rollouts=int(st.rollouts),
            states=int(st.distinct_states),
            expansions=int(st.expansions),
            edge_labels=int(st.edge_labels),
            raised_by_label=int(st.lazy_reevaluations),
            lower_bound=_finite(st.lower_bound),
            simulation_s=float(st.simulation_time_s),
            search_s=float(st.search_time_s),
            # times from the start of plan(): the seed search runs first
            first_rollout_s=(
                plan.seed.stats.first_simulation_s
                if plan.seed is not None and plan.seed.stats.first_simulation_s is not None
                else None
                if st.first_simulation_s is None
                else seed_time + st.first_simulation_s
            ),
            first_route_s=None if st.first_route_s is None else seed_time + st.first_route_s,
        )
    return rec


def _fmt(x: float | None, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def row(rec: dict) -> str:
    """One markdown table row of a record."""
    r = rec.get("routes", {})
    return (
        f"| {rec['family']} {rec['instance']} | {r.get('status', '-')} {_fmt(r.get('risk'), 'g')} "
        f"({_fmt(r.get('time_s'))} s) | {rec['status']} | {_fmt(rec['risk'], 'g')} | {rec['rollouts']} | "
        f"{_fmt(rec['time_s'])} | {_fmt(rec['first_rollout_s'], '.2f')} | {_fmt(rec['first_route_s'], '.2f')} | "
        f"{_fmt(rec['lower_bound'], 'g')} |"
    )


HEADER = (
    "| instance | routes union: status risk (time) | roadmap status | risk | rollouts | time s | "
    "first rollout s | first route s | LB at stop |\n|---|---|---|---|---|---|---|---|---|"
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_roadmap_search", description=__doc__.split("\n")[0])
    ap.add_argument("--family", nargs="+", default=["tabletop", "shelf"], choices=["tabletop", "shelf"])
    ap.add_argument("--instances", default="0-4", help="instance indices, e.g. 0-4 or 0,2,5 (default 0-4)")
    ap.add_argument("--budget", type=float, default=None, help="search time budget (s); default: the planner's")
    ap.add_argument("--no-seed", action="store_true", help="search the roadmap without the routes-union incumbent")
    ap.add_argument("--out", default="docs/bench-results/roadmap.jsonl", help="JSON-lines records (appended)")
    ap.add_argument("--cache-dir", default=".casco-cache")
    ap.add_argument("--smoke", action="store_true", help="instance 0 of each family, 20 s budget, no records")
    args = ap.parse_args(argv)
    instances = [0] if args.smoke else parse_instances(args.instances)
    budget = 20.0 if args.smoke else args.budget
    print(HEADER, flush=True)
    for family in args.family:
        for i in instances:
            rec = run_instance(family, i, budget, not args.no_seed, args.cache_dir)
            print(row(rec), flush=True)
            if not args.smoke and args.out:
                path = Path(args.out)
                path.parent.mkdir(parents=True, exist_ok=True)
                with path.open("a") as f:
                    f.write(json.dumps(rec) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
