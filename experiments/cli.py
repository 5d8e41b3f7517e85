"""``casco-robot bench``: the paper's evaluation (families x methods, replayed) and the topic benchmarks.

    casco-robot bench --family tabletop shelf --instances 20 --methods all --budget 300 \\
                      --nodes 1200 --routes 30 --sweep 20 --out bench-results
    casco-robot bench --out bench-results --report           # docs/benchmarks.md + plots
    casco-robot bench --smoke --out /some/dir --report       # 2 instances, small roadmap, short budget
    casco-robot bench --out bench-results --no-run --report out/report.md   # the report elsewhere
    casco-robot bench rollouts|roadmap|search|perception|calibration|execution|gap [args]
    casco-robot bench select --family tabletop shelf --count 40   # the instance table

Instance i of a family is the i-th layout seed that passes checks no planning method but
Collision-Free takes part in (at rest, goal IK exists, contact needed)
(``experiments/instances.json``, see :mod:`experiments.instances`).

Results are JSON lines in ``OUT/results.jsonl`` (sweep: ``OUT/sweep.jsonl``); rerunning the
same command skips what is already recorded. ``--executor ray [--address ADDR]`` runs every
(family, instance, method, configuration) as a Ray task (:mod:`experiments.ray_runner`). Each invocation appends its wall time and
configuration to ``OUT/runs.jsonl``, which the report states.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from casco_robot.instances import load_table
from experiments.environment import machine, software
from experiments.instances import CRITERION
from experiments.ray_runner import RayUnavailable, ray_session, run_ray
from experiments.records import append_record
from experiments.report import read_records, write_report
from experiments.runner import BenchConfig, run
from planning.baselines import METHODS
from planning.roadmap import RoadmapParams

DELEGATES = {
    "rollouts": "experiments.bench_rollouts",
    "roadmap": "experiments.bench_roadmap",
    "search": "experiments.bench_search",
    "perception": "experiments.bench_perception",
    "calibration": "calibration.bench",
    "execution": "experiments.bench_execution",
    "gap": "experiments.reality_gap",
    "select": "experiments.instances",
}

SMOKE = dict(instances=2, nodes=200, routes=4, budget=20.0, sweep=2)
REPORT_PATH = "docs/benchmarks.md"  # where --report and --no-run write the report unless told


def report_path(a: argparse.Namespace) -> Path:
    """The report's file: ``--report FILE`` (or the default), or the deprecated ``--report-path FILE``
    (``bench`` and ``bench gap`` alike)."""
    import warnings

    if a.report_path is None:
        return Path(a.report or REPORT_PATH)
    if a.report not in (None, REPORT_PATH, a.report_path):
        raise SystemExit(
            f"--report {a.report} and --report-path {a.report_path} name two files; give --report FILE alone"
        )
    warnings.warn(
        f"--report-path is deprecated; use --report {a.report_path} (--report now takes the report's file, "
        f"as in calibrate; alone it still writes {REPORT_PATH})",
        FutureWarning,
        stacklevel=3,
    )
    return Path(a.report_path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="casco-robot bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--family", nargs="+", choices=("tabletop", "shelf"), default=["tabletop", "shelf"])
    p.add_argument("--instances", type=int, default=20, help="instances 0..N-1 per family")
    p.add_argument("--first-instance", type=int, default=0)
    p.add_argument("--methods", nargs="+", default=["all"], help=f"'all' or some of {list(METHODS)}")
    p.add_argument("--budget", type=float, default=300.0, help="per-run planning budget (s)")
    p.add_argument(
        "--force-limit",
        type=float,
        default=None,
        metavar="N",
        help="the robot section's force limit for the rollouts and the replay (a push above N is blocked; "
        "its records are another configuration, '-FN'); default off",
    )
    p.add_argument(
        "--nodes", type=int, default=RoadmapParams().n_nodes, help="roadmap nodes N (default: the planner's)"
    )
    p.add_argument(
        "--routes", type=int, default=RoadmapParams().n_routes, help="diversified routes K (default: the planner's)"
    )
    p.add_argument(
        "--sweep", type=int, default=0, help="roadmap sweep: this many roadmap seeds over instance 0 of each family"
    )
    p.add_argument("--sweep-methods", nargs="+", default=["all"])
    p.add_argument(
        "--workers", type=int, default=2, help="worker processes (local pool), or CPUs of the local Ray instance"
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: a pool of worker processes on this machine; ray: one Ray task per run (pip install 'casco-robot[cluster]')",
    )
    p.add_argument(
        "--address",
        default=None,
        help="with --executor ray: a running Ray cluster (e.g. HEAD_IP:6379, or 'auto'); "
        "without it a local Ray instance is started for the run",
    )
    p.add_argument("--out", default="bench-results", help="results directory")
    p.add_argument("--cache-dir", default=".casco-cache", help="roadmap cache")
    p.add_argument(
        "--report",
        nargs="?",
        const=REPORT_PATH,
        default=None,
        metavar="FILE",
        help="write the report from the results to FILE (after running, if anything is pending); "
        f"FILE defaults to {REPORT_PATH}, as with `calibrate --report FILE`",
    )
    # the spelling before --report took its file (kept working, with a one-line deprecation warning)
    p.add_argument("--report-path", default=None, help=argparse.SUPPRESS)
    p.add_argument("--no-run", action="store_true", help="only write the report")
    p.add_argument("--smoke", action="store_true", help=f"smoke configuration {SMOKE}")
    p.add_argument("--quiet", action="store_true")
    return p


def _methods(names: list[str]) -> list[str]:
    if names == ["all"]:
        return list(METHODS)
    bad = [m for m in names if m not in METHODS]
    if bad:
        raise SystemExit(f"unknown methods {bad}; methods are {list(METHODS)} or 'all'")
    return names


def bench_main(argv: list[str] | None = None) -> int:
    """Entry point of ``casco-robot bench``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in DELEGATES:
        import importlib

        rc = importlib.import_module(DELEGATES[argv[0]]).main(argv[1:])
        return rc if isinstance(rc, int) else 0
    a = _parser().parse_args(argv)
    if a.smoke:
        for k, v in SMOKE.items():
            if _parser().get_default(k) == getattr(a, k):
                setattr(a, k, v)

    report = report_path(a)  # before any work: a deprecated spelling is said at once, a conflict refused
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    methods = _methods(a.methods)
    if a.force_limit is not None and not (0 < a.force_limit < float("inf")):
        raise SystemExit(f"bench: --force-limit must be a force > 0 N, got {a.force_limit}")
    cfg = BenchConfig(n_nodes=a.nodes, n_routes=a.routes, budget_s=a.budget, force_limit=a.force_limit)
    if a.address and a.executor != "ray":
        raise SystemExit("bench: --address is the Ray cluster of --executor ray; add --executor ray")
    if a.workers < 1:
        raise SystemExit(f"bench: --workers must be >= 1, got {a.workers}")
    if not a.no_run:
        rc = _run_benchmark(a, argv, out, methods, cfg)
        if rc:
            return rc
    if a.report or a.no_run:
        records = read_records(out / "results.jsonl")
        if not records:  # before the report's folder is created or a plot of nothing is tried
            raise SystemExit(f"no benchmark records in {out / 'results.jsonl'} to report; run the benchmark first")
        sweep = read_records(out / "sweep.jsonl")
        runs = read_records(out / "runs.jsonl")
        path = write_report(records, report, sweep=sweep, header=report_header(records, sweep, runs))
        if not a.quiet:
            print(f"report: {path}")
    return 0


Execute = Callable[[Path, Sequence[int], list[str], list[BenchConfig]], dict]


def _executor(a: argparse.Namespace) -> Execute:
    """How the runs are carried out: a local pool of worker processes, or Ray tasks."""
    if a.executor == "ray":

        def execute(path: Path, instances: Sequence[int], meths: list[str], cfgs: list[BenchConfig]) -> dict:
            return run_ray(
                path,
                a.family,
                instances,
                meths,
                cfgs,
                address=a.address,
                num_cpus=a.workers,
                cache_dir=a.cache_dir,
                progress=not a.quiet,
            )
    else:

        def execute(path: Path, instances: Sequence[int], meths: list[str], cfgs: list[BenchConfig]) -> dict:
            return run(path, a.family, instances, meths, cfgs, a.workers, a.cache_dir, not a.quiet)

    return execute


def _run_benchmark(a: argparse.Namespace, argv: list[str], out: Path, methods: list[str], cfg: BenchConfig) -> int:
    """The runs (main configuration, then the roadmap sweep) and their entry in ``OUT/runs.jsonl``; the exit
    code (0: every run recorded)."""
    t0 = time.time()
    from contextlib import nullcontext

    execute = _executor(a)
    try:
        with (
            ray_session(a.address, a.workers) if a.executor == "ray" else nullcontext(0.0) as startup
        ):  # one Ray start for both
            res = execute(
                out / "results.jsonl", range(a.first_instance, a.first_instance + a.instances), methods, [cfg]
            )
            sw = {"jobs": 0, "records": 0, "failed": 0, "wall_time_s": 0.0}
            if a.sweep:
                sweep_cfgs = [
                    BenchConfig(
                        n_nodes=a.nodes, n_routes=a.routes, budget_s=a.budget, roadmap_seed=s, force_limit=a.force_limit
                    )
                    for s in range(1, a.sweep + 1)
                ]
                sw = execute(out / "sweep.jsonl", [a.first_instance], _methods(a.sweep_methods), sweep_cfgs)
    except KeyboardInterrupt:
        # one line, no traceback: the workers are stopped and every finished run is recorded
        print(
            f"bench: interrupted; finished runs are recorded in {out}; run the same command again to continue",
            file=sys.stderr,
        )
        return 130
    except RayUnavailable as e:
        print(f"bench: {e}", file=sys.stderr)
        return 2
    meta = dict(
        argv=argv,
        families=a.family,
        instances=a.instances,
        methods=methods,
        config=cfg.name,
        sweep=a.sweep,
        started=t0,
        wall_time_s=time.time() - t0,
        main=res,
        sweep_run=sw,
        machine=machine(),
        software=software(),
        executor=a.executor,
        startup_s=startup,
    )
    append_record(out / "runs.jsonl", meta)  # whole or not at all, OutputError naming the file
    if not a.quiet:
        print(f"bench: {res['records']} runs + {sw['records']} sweep runs in {meta['wall_time_s']:.0f} s -> {out}")
    failed = res.get("failed", 0) + sw.get("failed", 0)
    if failed:
        errs = res.get("errors", []) + sw.get("errors", [])
        print(
            f"bench: {failed} runs failed and are not recorded (the same command retries them)"
            + (f"; first: {errs[0]}" if errs else ""),
            file=sys.stderr,
        )
        return 1
    return 0


def _instance_line(records: list[dict]) -> str:
    """Which layouts the instances are and how they were chosen (the verified table)."""
    try:
        table = load_table()
    except Exception as e:  # the report still states what it can
        return f"- Instance table: unreadable ({e})."
    parts = []
    for f in sorted({r["family"] for r in records}):
        seeds = sorted({(r["instance"], r["layout_seed"]) for r in records if r["family"] == f and "layout_seed" in r})
        rejected = table["families"].get(f, {}).get("rejected", {})
        reasons: dict[str, int] = {}
        for why in rejected.values():
            reasons[why] = reasons.get(why, 0) + 1
        parts.append(
            f"{f} layout seeds {[s for _, s in seeds]} ({len(rejected)} layouts rejected before the last: "
            + (", ".join(f"{n} × {why}" for why, n in sorted(reasons.items())) or "none")
            + ")"
        )
    return (
        "- Instance i is the i-th layout of its family that passes the check of `casco-robot bench select` "
        f"(`experiments/instances.json`: {CRITERION}; the planner's default roadmap, roadmap seed 0): "
        + "; ".join(parts)
        + "."
    )


def report_header(records: list[dict], sweep: list[dict], runs: list[dict]) -> str:
    """What was run, on what, for how long (from the records themselves)."""
    configs = sorted({r["config"] for r in records})
    fams = sorted({r["family"] for r in records})
    inst = {f: sorted({r["instance"] for r in records if r["family"] == f}) for f in fams}
    wall = sum(r.get("wall_time_s", 0.0) for r in runs)
    cmds = ["casco-robot bench " + " ".join(r.get("argv", [])) for r in runs]
    lines = [
        "# Benchmarks: CaSCo and baselines, replay-evaluated",
        "",
        "Generated by `casco-robot bench ... --report` from the JSON-lines results; every number below comes from those records.",
        "",
        f"- Machine: {runs[-1]['machine'] if runs else machine()}.",
        f"- Software: {runs[-1].get('software', 'not recorded') if runs else software()}.",
        f"- Total wall time of the runs behind this report: {wall:.0f} s ({wall / 60:.1f} min) over {len(runs)} invocation(s).",
        f"- Configurations: {', '.join(configs)} (N roadmap nodes, K routes, B per-run budget in s, rs roadmap seed, graph = union of the K routes).",
        "- Instances: " + "; ".join(f"{f} {len(inst[f])} ({inst[f][0]}..{inst[f][-1]})" for f in fams if inst[f]) + ".",
        _instance_line(records),
        f"- Sweep: {len({r['config'] for r in sweep})} roadmaps over instance {sorted({r['instance'] for r in sweep})} per family."
        if sweep
        else "- Sweep: not run.",
        "- Commands: " + "; ".join(f"`{c}`" for c in cmds) if cmds else "",
        "- Success = the replayed path reaches the goal with no failure. A search stopped by the budget (status `budget`) is evaluated on the best route it had found; with none it is a failure.",
        "- Each run is one process on one core (two workers on the two cores); CaSCo-certain (the certain-displacement bound) is the reference of Tables I-II (every optimal variant returns the same planned risk), with one transition per batch, since both cores are already busy; the planner's default heuristic (`planning.planner.FAST_HEURISTIC`) is CaSCo-Dijkstra's. Planning time excludes roadmap construction; every search method runs on a fresh transition model (no edge data warm from the method before).",
        "- Medians of a method are over its own successful runs; Table II pairs each method with CaSCo on the instances where both succeeded, which is the like-for-like comparison when a baseline succeeds only on the easiest instances.",
        "- Risk weights by level 0..4: 0, 1, 3, 10, 30. Displacement = sum over objects of the distance between final and initial origin (m).",
    ]
    short = []
    for f in fams:
        if len(inst[f]) < 20:
            short.append(f"{f} has {len(inst[f])} instances, not 20")
    budgets = sorted({r["budget_s"] for r in records})
    if budgets and max(budgets) < 300:
        short.append(f"the per-run budget is {', '.join(f'{b:g}' for b in budgets)} s, not 300 s")
    nodes = sorted({(r["n_nodes"], r["n_routes"]) for r in records})
    full = (RoadmapParams().n_nodes, RoadmapParams().n_routes)
    if any(nk != full for nk in nodes):
        short.append(f"roadmaps (N, K) = {nodes}, not the planner's {full}")
    n_sweep = len({r["config"] for r in sweep})
    if n_sweep < 20:
        short.append(f"the sweep has {n_sweep} roadmaps, not 20")
    budget_runs = sum(r.get("status") == "budget" for r in records)
    if budget_runs:
        short.append(
            f"{budget_runs}/{len(records)} runs were stopped by the budget, so their routes are not proved optimal and their times are the budget"
        )
    if short:
        lines += ["", "**Not at the issue's full scale:** " + "; ".join(short) + "."]
    st: dict[str, dict[str, int]] = {}
    for r in records:
        st.setdefault(r["method"], {}).setdefault(r["status"], 0)
        st[r["method"]][r["status"]] += 1
    lines += [
        "",
        "Search outcomes per method (all families): "
        + "; ".join(f"{m}: " + ", ".join(f"{k} {v}" for k, v in sorted(s.items())) for m, s in st.items()),
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(bench_main())
