"""Benchmark runner: methods x instances in worker processes, replay-evaluated, resumable JSON lines.

A *job* is one (family, instance, roadmap seed): the worker builds the scene, the planner
(roadmap cached on disk) and the static labels once, then runs every pending method of that
job with the per-run time budget (each search method on a fresh transition model, so none
finds edge data warm from the one before), replays each returned path in a fresh simulation
(:mod:`experiments.replay`) and appends one JSON line per (job, method) to the results file
(one ``write`` per line on an append-mode file, so lines from the two workers never mix).

Only plain values cross process boundaries (family name, integers, option dicts); workers
build everything themselves. A record's key is (family, instance, method, config); a rerun
skips keys already recorded and redoes the rest, and a line cut short by an interruption is
dropped when the file is reopened.

Budget outcomes are reported as they are: a search stopped by the budget ("budget") is
evaluated on the best route it found, if any; with no route it is a failure.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from planning.baselines import METHODS

SEARCH_METHODS = ("direct_only_dynamic", "casco_dijkstra", "casco_hmcr", "casco_fast")


@dataclass
class BenchConfig:
    """One benchmark configuration (every field enters the record's ``config`` name except workers/paths).

    Fields:
        n_nodes: roadmap nodes N (paper: 1200).
        n_routes: diversified routes K (paper: 15).
        budget_s: per-run planning time budget of the search methods (paper: 300 s).
        roadmap_seed: PRM sampling seed (the sweep varies it over one layout).
        graph: "routes" (union of the K routes, the paper's setting) or "roadmap".
        batch_size: transitions casco_fast simulates per batch (in the worker, one process).
    """

    n_nodes: int = 1200
    n_routes: int = 15
    budget_s: float = 300.0
    roadmap_seed: int = 0
    graph: str = "routes"
    batch_size: int = 1

    @property
    def name(self) -> str:
        return f"N{self.n_nodes}-K{self.n_routes}-B{self.budget_s:g}-rs{self.roadmap_seed}-{self.graph}"


@dataclass
class Job:
    family: str
    instance: int
    methods: list[str]
    config: dict = field(default_factory=dict)


def record_key(r: dict) -> tuple:
    return (r["family"], int(r["instance"]), r["method"], r["config"])


def load_done(path: Path) -> dict[tuple, dict]:
    """Complete records of ``path`` by key (later lines win). Rewrites the file without cut-short lines."""
    done: dict[tuple, dict] = {}
    if not path.exists():
        return done
    good, bad = [], 0
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            bad += 1
            continue
        if not isinstance(r, dict) or not r.get("done"):
            bad += 1
            continue
        good.append(line)
        done[record_key(r)] = r
    if bad or (path.stat().st_size and not path.read_bytes().endswith(b"\n")):
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text("".join(g + "\n" for g in good))
        os.replace(tmp, path)
    return done


def _append(path: str, record: dict) -> None:
    data = (json.dumps(record, sort_keys=True) + "\n").encode()
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
    finally:
        os.close(fd)


def scene_risks(scene) -> np.ndarray:
    """r_i = w_{l_i} with the default weights (0, 1, 3, 10, 30) from each object's risk level."""
    from risk.levels import RiskWeights

    w = RiskWeights()
    return np.array([w[o.risk_level] for o in scene.objects], dtype=float)


def run_job(family: str, instance: int, methods: Sequence[str], config: dict, out_path: str, cache_dir: str | None) -> list[dict]:
    """Plan with every method on one instance, replay each path, append and return the records."""
    from experiments.replay import replay_path
    from experiments.instances import benchmark_instance, table_roadmap_params
    from planning.baselines import StaticLabels, run_method
    from planning.planner import Planner, PlannerOptions, planner_search_options

    cfg = BenchConfig(**config)
    scene = benchmark_instance(family, instance)
    risks = scene_risks(scene)
    base = dict(family=family, instance=int(instance), layout_seed=int(scene.metadata["seed"]), config=cfg.name, n_nodes=cfg.n_nodes, n_routes=cfg.n_routes, budget_s=cfg.budget_s,
                roadmap_seed=cfg.roadmap_seed, n_objects=len(scene.objects), object_risks=risks.tolist(), object_names=[o.name for o in scene.objects])
    # the roadmap family the instances were verified on (experiments.instances.TABLE_ROADMAP); pool workers cannot fork
    params = table_roadmap_params(cfg.n_nodes, cfg.n_routes, cfg.roadmap_seed, workers=1)
    out: list[dict] = []
    t0 = time.perf_counter()
    try:
        planner = Planner(scene, risks, PlannerOptions(graph=cfg.graph, roadmap=params, cache_dir=cache_dir))
    except Exception as e:  # an instance the planner cannot set up is a failure of every method, recorded
        for m in methods:
            r = dict(base, method=m, status="setup error", success=False, failure=f"{type(e).__name__}: {e}", planned_cost=None, realized_risk=None,
                     direct_count=None, cascade_count=None, displacement_m=None, planning_time_s=None, states=0, rollouts=0, shortcuts=0,
                     path=[], displaced=[], setup_time_s=time.perf_counter() - t0, replay_time_s=0.0, done=True)
            _append(out_path, r)
            out.append(r)
        return out
    setup = time.perf_counter() - t0
    try:
        labels = StaticLabels(planner)
        # the planner's problem (simple paths, risk-only stopping) for every search method
        search = planner_search_options(time_budget_s=cfg.budget_s, batch_size=1)
        for m in methods:
            so = planner_search_options(time_budget_s=cfg.budget_s, batch_size=cfg.batch_size) if m == "casco_fast" else search
            if m in SEARCH_METHODS:
                planner.fresh_model()  # no edge data left warm by the previous method: each search pays its own
            res = run_method(planner, m, so, labels)
            rep = replay_path(scene, planner.roadmap.configs, res.path, risks, goals=[int(g) for g in planner.roadmap.goals], options=planner.options.rollout)
            r = dict(base, method=m, status=res.status, success=bool(rep.success), failure=rep.failure,
                     planned_cost=None if not np.isfinite(res.planned_cost) else float(res.planned_cost),
                     realized_risk=rep.realized_risk, direct_count=rep.direct_count, cascade_count=rep.cascade_count,
                     displacement_m=rep.displacement_m, planning_time_s=res.planning_time_s, states=int(res.states), rollouts=int(res.rollouts),
                     shortcuts=int(res.shortcuts), path=[int(v) for v in res.path], path_edges=max(0, len(res.path) - 1), edges_replayed=rep.edges_replayed,
                     displaced=[int(i) for i in range(len(scene.objects)) if rep.displaced >> i & 1],
                     direct=[int(i) for i in range(len(scene.objects)) if rep.direct >> i & 1],
                     setup_time_s=setup, replay_time_s=rep.replay_time_s, done=True)
            if res.search is not None:
                r["predicted_risk"] = float(res.search.risk) if np.isfinite(res.search.risk) else None
            _append(out_path, r)
            out.append(r)
    finally:
        planner.close()
    return out


def _run_job_args(args) -> list[dict]:
    return run_job(*args)


def pending_jobs(out_path: Path, families: Sequence[str], instances: Sequence[int], methods: Sequence[str], configs: Sequence[BenchConfig]) -> list[Job]:
    """Jobs (family, instance, config) with the methods not yet recorded in ``out_path``."""
    for m in methods:
        if m not in METHODS:
            raise ValueError(f"unknown method {m!r}; methods are {list(METHODS)}")
    done = load_done(out_path)
    jobs = []
    for cfg in configs:
        for fam in families:
            for i in instances:
                todo = [m for m in methods if (fam, int(i), m, cfg.name) not in done]
                if todo:
                    jobs.append(Job(fam, int(i), todo, asdict(cfg)))
    return jobs


def run(out_path: str | Path, families: Sequence[str], instances: Sequence[int], methods: Sequence[str], configs: Sequence[BenchConfig],
        workers: int = 2, cache_dir: str | None = ".casco-cache", progress: bool = True) -> dict:
    """Run every pending job; returns {"jobs": n, "records": n, "wall_time_s": s}. Records go to ``out_path``."""
    from tqdm import tqdm

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    jobs = pending_jobs(out_path, families, instances, methods, configs)
    t0 = time.perf_counter()
    n = 0
    args = [(j.family, j.instance, j.methods, j.config, str(out_path), cache_dir) for j in jobs]
    bar = tqdm(total=sum(len(j.methods) for j in jobs), desc="bench", unit="run", disable=not progress)
    if workers <= 1 or len(args) <= 1:
        for a in args:
            rs = run_job(*a)
            n += len(rs)
            bar.update(len(rs))
    else:
        ctx = mp.get_context("spawn")  # fresh interpreters: no inherited MuJoCo state or threads
        with ctx.Pool(min(workers, len(args)), maxtasksperchild=1) as pool:
            for rs in pool.imap_unordered(_run_job_args, args):
                n += len(rs)
                bar.update(len(rs))
    bar.close()
    return {"jobs": len(jobs), "records": n, "wall_time_s": time.perf_counter() - t0}
