"""Planning-time benchmark of the planner's default search on the verified benchmark instances.

    python -m experiments.bench_planning_time [--families shelf,tabletop] [--instances 0-5]
                                              [--heuristic zero] [--workers default] [--rounds 1]
                                              [--json OUT] [--cache-dir DIR]

Per instance: wall and CPU seconds of ``Planner.plan`` (roadmap loaded beforehand, a fresh
transition model per run), the search's status, cost and route length, the rollouts the search
used (``SearchStats.rollouts``) and the physics rollouts the model ran (``RolloutStats.rollouts``:
more with speculative rollouts, whose unused ones are wasted work on an idle core). Then the
median wall and CPU seconds per family. ``--rounds`` > 1 alternates the configurations given by
``--heuristic`` / ``--workers`` (comma-separated: every combination) instance by instance, so a
drift of the machine's load hits all alike. ``--json`` writes the rows (for comparing answers).

Run it with the machine otherwise idle for headline figures (``uptime`` first): the wall time
of a search is CPU-bound and a second process on the cores inflates it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import time
from dataclasses import replace

from casco_robot.instances import benchmark_instance
from experiments.instances import parse_instances
from planning.planner import FAST_HEURISTIC, Planner, PlannerOptions, planner_search_options
from planning.rollout import RolloutOptions
from planning.search import SearchOptions
from risk.levels import RiskWeights
from risk.report import risks_vector


def parse_workers(text: str) -> int | None:
    """'default' (None: the RolloutOptions default) or a thread count."""
    return None if text == "default" else int(text)


def search_options(heuristic: str) -> SearchOptions:
    """The planner's default search with ``heuristic``; "certain-lazy" = "certain" with every edge's label
    computed when its entry is first popped (certain_edge_limit 0) instead of all before the first rollout."""
    if heuristic == "certain-lazy":
        return planner_search_options(heuristic="certain", certain_edge_limit=0)
    return planner_search_options(heuristic=heuristic)


def plan_once(family: str, i: int, heuristic: str, workers: int | None, cache_dir: str | None) -> dict:
    """One default search of instance ``i`` (``workers``: RolloutOptions.workers)."""
    scene = benchmark_instance(family, i)
    weights = RiskWeights()
    risks = risks_vector(scene, weights)
    opts = PlannerOptions(
        rollout=RolloutOptions() if workers is None else replace(RolloutOptions(), workers=workers),
        search=search_options(heuristic),
        cache_dir=cache_dir,
    )
    with Planner(scene, risks, opts) as planner:
        t, c = time.perf_counter(), time.process_time()
        res = planner.plan()
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        ms = planner.model.stats
        s = res.search
        return dict(
            name=f"{family}-{i}",
            family=family,
            heuristic=heuristic,
            workers="default" if workers is None else str(workers),
            status=s.status,
            cost=s.cost,
            length=s.length,
            path=list(s.path),
            wall_s=wall,
            cpu_s=cpu,
            rollouts=s.stats.rollouts,
            physics_rollouts=ms.rollouts,
            speculative_used=getattr(ms, "speculative_used", 0),
            threads=getattr(planner.model, "threads", 1),
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", default="shelf,tabletop")
    ap.add_argument("--instances", default="0-5")
    ap.add_argument(
        "--heuristic", default=FAST_HEURISTIC, help="comma-separated search heuristics (default: the planner's)"
    )
    ap.add_argument("--workers", default="default", help="comma-separated RolloutOptions.workers (int or 'default')")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--json", default=None)
    ap.add_argument("--cache-dir", default=".casco-cache")
    a = ap.parse_args(argv)
    configs = list(itertools.product(a.heuristic.split(","), [parse_workers(w) for w in a.workers.split(",")]))
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} CPUs; configs {configs}", flush=True)
    rows = []
    for family in a.families.split(","):
        for i in parse_instances(a.instances):
            for r in range(a.rounds):
                for h, w in configs:
                    row = plan_once(family, i, h, w, a.cache_dir)
                    row["round"] = r
                    rows.append(row)
                    print(
                        f"  {row['name']:<12} {h:<8} workers {row['workers']:<7} {row['status']:<8} cost {row['cost']:<6g} "
                        f"{row['wall_s']:6.2f} s wall {row['cpu_s']:6.2f} s CPU  rollouts {row['rollouts']:3d} "
                        f"(physics {row['physics_rollouts']:3d}, speculative used {row['speculative_used']:3d}, "
                        f"threads {row['threads']})",
                        flush=True,
                    )
    print("\nmedian over instances (and rounds):")
    for family in a.families.split(","):
        for h, w in configs:
            sel = [
                r
                for r in rows
                if r["family"] == family
                and r["heuristic"] == h
                and r["workers"] == ("default" if w is None else str(w))
            ]
            print(
                f"  {family:<9} {h:<8} workers {'default' if w is None else w!s:<7} wall {statistics.median(r['wall_s'] for r in sel):5.2f} s  "
                f"CPU {statistics.median(r['cpu_s'] for r in sel):5.2f} s  "
                f"rollouts {sum(r['rollouts'] for r in sel)} (physics {sum(r['physics_rollouts'] for r in sel)})"
            )
    print(f"load average {os.getloadavg()[0]:.2f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
