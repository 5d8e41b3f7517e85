"""Benchmark runner: methods x instances in worker processes, replay-evaluated, resumable JSON lines.

A *job* is one (family, instance, roadmap seed): the worker builds the scene, the planner
(roadmap cached on disk) and the static labels once, then runs every pending method of that
job with the per-run time budget (each search method on a fresh transition model, so none
finds edge data warm from the one before) and replays each returned path in a fresh simulation
(:mod:`experiments.replay`). Each record goes back to the driver as soon as its method is done;
the driver alone appends it to the results file (one ``write`` per line), so a worker that dies
mid-method leaves nothing behind, and workers die with the driver (parent-death signal plus a
watchdog), so a killed driver leaves no process writing or computing. ``--executor ray`` runs
the same records as Ray tasks (:mod:`experiments.ray_runner`).

Only plain values cross process boundaries (family name, integers, option dicts); workers
build everything themselves. A record's key is (family, instance, method, config); a rerun
skips keys already recorded and redoes the rest, and a line cut short by an interruption is
dropped when the file is reopened.

Budget outcomes are reported as they are: a search stopped by the budget ("budget") is
evaluated on the best route it found, if any; with no route it is a failure.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.context import SpawnContext
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import cast

import numpy as np

from casco_robot.instances import benchmark_instance
from casco_robot.objectsets import bits
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Scene
from experiments.environment import environment
from experiments.records import holds_results_lock
from experiments.replay import ReplayResult, replay_path
from planning.baselines import METHODS, SEARCH_METHODS, MethodResult, StaticLabels, run_method
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.roadmap import RoadmapParams
from planning.rollout import RolloutOptions
from risk.report import risks_vector


@dataclass
class BenchConfig:
    """One benchmark configuration (every field enters the record's ``config`` name except workers/paths).

    Fields:
        n_nodes: roadmap nodes N (paper: 1200).
        n_routes: diversified routes K (paper: 15).
        budget_s: per-run planning time budget of the search methods (paper: 300 s).
        roadmap_seed: PRM sampling seed (the sweep varies it over one layout).
        graph: "routes" (union of the K routes, the paper's setting) or "roadmap".
        batch_size: transitions casco_certain simulates per batch (in the worker, one process).
        force_limit: the robot section's force limit (N) for the planner's rollouts and the replay
            (a push above it is "blocked", as the real arm's stop); None: off.
    """

    n_nodes: int = 1200
    n_routes: int = 15
    budget_s: float = 300.0
    roadmap_seed: int = 0
    graph: str = "routes"
    batch_size: int = 1
    force_limit: float | None = None

    @property
    def name(self) -> str:
        name = f"N{self.n_nodes}-K{self.n_routes}-B{self.budget_s:g}-rs{self.roadmap_seed}-{self.graph}"
        return name if self.force_limit is None else f"{name}-F{self.force_limit:g}"  # unlimited names as before


@dataclass
class Job:
    family: str
    instance: int
    methods: list[str]
    config: dict = field(default_factory=dict)


def record_key(r: dict) -> tuple:
    return (r["family"], int(r["instance"]), r["method"], r["config"])


def load_done(path: Path, key: Callable[[dict], tuple] = record_key) -> dict[tuple, dict]:
    """Complete records of ``path`` by ``key`` (later lines win). Rewrites the file without cut-short lines."""
    import warnings

    from casco_robot.jsondoc import write_bytes_atomic
    from experiments.records import ResultsFileWarning, read_jsonl, skipped_lines_message

    done: dict[tuple, dict] = {}
    if not path.exists():
        return done
    lines, problems = read_jsonl(path)
    good = []
    for line, r in lines:
        try:
            if not r.get("done"):
                raise KeyError("done")
            done[key(r)] = r
        except (KeyError, TypeError, ValueError):
            problems.append(f"a record without its key or not done: {line[:60]!r}")
            continue
        good.append(line)
    if problems:
        msg = skipped_lines_message(path, problems, "they are removed from the file and their runs done again")
        warnings.warn(msg, ResultsFileWarning, stacklevel=2)
    if problems or (path.stat().st_size and not path.read_bytes().endswith(b"\n")):
        write_bytes_atomic(path, b"".join(g + b"\n" for g in good))  # atomic: a full disk leaves the file as it was
    return done


def _append(path: str, record: dict) -> None:
    from experiments.records import append_record

    append_record(path, record)  # whole or not at all, OutputError naming the file


def _base_record(family: str, instance: int, cfg: BenchConfig, scene: Scene, risks: np.ndarray) -> dict:
    """The fields every record of a job shares: the instance, its objects and the configuration."""
    return dict(
        family=family,
        instance=int(instance),
        environment=environment(),
        layout_seed=int(scene.metadata["seed"]),
        config=cfg.name,
        n_nodes=cfg.n_nodes,
        n_routes=cfg.n_routes,
        budget_s=cfg.budget_s,
        roadmap_seed=cfg.roadmap_seed,
        n_objects=len(scene.objects),
        object_risks=risks.tolist(),
        object_names=[o.name for o in scene.objects],
    )


def _setup_error_record(base: dict, method: str, error: Exception, setup_time: float) -> dict:
    """The record of a method on an instance the planner could not set up: a failure, recorded."""
    return dict(
        base,
        method=method,
        status="setup error",
        success=False,
        failure=f"{type(error).__name__}: {error}",
        planned_cost=None,
        realized_risk=None,
        direct_count=None,
        cascade_count=None,
        displacement_m=None,
        planning_time_s=None,
        states=0,
        rollouts=0,
        shortcuts=0,
        path=[],
        displaced=[],
        setup_time_s=setup_time,
        replay_time_s=0.0,
        done=True,
    )


def _method_record(
    base: dict, method: str, res: MethodResult, rep: ReplayResult, setup: float, max_free_deviation: float
) -> dict:
    """The record of a method's run: what it planned and what the replay of its path did; a search
    method's also its failed transitions by kind and the free arm's largest deviation in its rollouts."""
    r = dict(
        base,
        method=method,
        status=res.status,
        success=bool(rep.success),
        failure=rep.failure,
        planned_cost=None if not np.isfinite(res.planned_cost) else float(res.planned_cost),
        realized_risk=rep.realized_risk,
        direct_count=rep.direct_count,
        cascade_count=rep.cascade_count,
        displacement_m=rep.displacement_m,
        planning_time_s=res.planning_time_s,
        states=int(res.states),
        rollouts=int(res.rollouts),
        shortcuts=int(res.shortcuts),
        path=[int(v) for v in res.path],
        path_edges=max(0, len(res.path) - 1),
        edges_replayed=rep.edges_replayed,
        displaced=bits(rep.displaced),
        direct=bits(rep.direct),
        setup_time_s=setup,
        replay_time_s=rep.replay_time_s,
        done=True,
        peak_force_n=rep.peak_force_n,
        edge_peak_forces=rep.edge_peak_forces,
    )
    if res.search is not None:
        r["predicted_risk"] = float(res.search.risk) if np.isfinite(res.search.risk) else None
        r["failure_kinds"] = dict(sorted(res.search.stats.failure_kinds.items()))
        r["max_free_deviation_m"] = float(max_free_deviation)
    return r


def job_records(
    family: str, instance: int, methods: Sequence[str], config: dict, cache_dir: str | None
) -> Iterator[dict]:
    """Plan with every method on one instance and replay each path; yields one record per method as it completes.

    Builds everything from plain values (the instance id through the instance table, the
    configuration's roadmap parameters), so it runs the same in a pool worker and in a Ray task.
    """
    cfg = BenchConfig(**config)
    scene = benchmark_instance(family, instance)
    risks = risks_vector(scene)  # the default weights (0, 1, 3, 10, 30)
    base = _base_record(family, instance, cfg, scene, risks)
    params = RoadmapParams(
        n_nodes=cfg.n_nodes, n_routes=cfg.n_routes, seed=cfg.roadmap_seed, workers=1
    )  # a worker holds one core: no nested pool
    t0 = time.perf_counter()
    try:
        rollout = RolloutOptions(robot=RobotSettings(force_limit=cfg.force_limit))
        planner = Planner(
            scene, risks, PlannerOptions(graph=cfg.graph, roadmap=params, rollout=rollout, cache_dir=cache_dir)
        )
    except Exception as e:  # an instance the planner cannot set up is a failure of every method, recorded
        for m in methods:
            yield _setup_error_record(base, m, e, time.perf_counter() - t0)
        return
    setup = time.perf_counter() - t0
    try:
        labels = None  # the static labels of the non-search methods, computed once when the first needs them
        # the planner's problem (simple paths, risk-only stopping) for every search method
        search = planner_search_options(time_budget_s=cfg.budget_s, batch_size=1)
        for m in methods:
            so = (
                planner_search_options(time_budget_s=cfg.budget_s, batch_size=cfg.batch_size)
                if m == "casco_certain"
                else search
            )
            if m in SEARCH_METHODS:
                planner.fresh_model()  # no edge data left warm by the previous method: each search pays its own
            elif labels is None:
                labels = StaticLabels(planner)
            res = run_method(planner, m, so, labels)
            rep = replay_path(
                scene,
                planner.roadmap.configs,
                res.path,
                risks,
                goals=[int(g) for g in planner.roadmap.goals],
                options=planner.options.rollout,
            )
            yield _method_record(base, m, res, rep, setup, planner.model.stats.max_free_deviation)
    finally:
        planner.close()


def run_job(
    family: str, instance: int, methods: Sequence[str], config: dict, out_path: str, cache_dir: str | None
) -> list[dict]:
    """In the driver's own process: every method of one job, each record appended as it completes."""
    out = []
    for r in job_records(family, instance, methods, config, cache_dir):
        _append(out_path, r)
        out.append(r)
    return out


class ResultsWriter:
    """The driver's results file: the one writer, one ``write`` per line, never a key twice.
    ``key``: a record's identity (another benchmark's records have other keys)."""

    def __init__(self, path: Path, key: Callable[[dict], tuple] = record_key) -> None:
        self.path = Path(path)
        self.key = key
        self.done = set(load_done(self.path, key))
        self.written = 0

    def append(self, record: dict) -> bool:
        key = self.key(record)
        if key in self.done:  # a retried job can finish a method twice; the first record stands
            return False
        _append(str(self.path), record)
        self.done.add(key)
        self.written += 1
        return True


class Progress:
    """One bar on the driver over every run (job x method): done, running and failed."""

    def __init__(self, total: int, enabled: bool, desc: str = "bench") -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=desc, unit="run", disable=not enabled)
        self.running = 0
        self.failed = 0

    def update(self, done: int = 0, running: int | None = None, failed: int = 0) -> None:
        self.failed += failed
        if running is not None:
            self.running = running
        self.bar.set_postfix_str(f"running {self.running}, failed {self.failed}", refresh=False)
        self.bar.update(done)

    def close(self) -> None:
        self.bar.close()


def _set_parent_death_signal() -> None:
    """Linux: the kernel sends SIGKILL to this process when the process that started it dies."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def _watch_parent(parent: int) -> None:
    """Any POSIX: exit as soon as the driver is gone (a worker outliving it would only waste the cores)."""
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(0.5)


def _pool_worker(conn: Connection, parent: int, job: tuple) -> None:
    """A pool worker: runs one job, sends each record to the driver over its own pipe; never writes files."""
    _set_parent_death_signal()
    if os.getppid() != parent:  # the driver died before the death signal was armed
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    from tqdm import tqdm

    # tqdm's default lock is a named semaphore in a spawned interpreter; one held by a worker the
    # driver kills on Ctrl-C would be reported as leaked. A worker shows no bars: a thread lock does
    tqdm.set_lock(threading.RLock())
    family, instance, methods, config, cache_dir = job
    for r in job_records(family, instance, methods, config, cache_dir):
        conn.send(("record", r))
    conn.send(("done", None))
    conn.close()


def _start_worker(ctx: SpawnContext, job: Job, cache_dir: str | None) -> tuple[BaseProcess, Connection]:
    """Start one pool worker on ``job``; it inherits an ignored SIGINT, so Ctrl-C reaches the driver alone."""
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(
        target=_pool_worker,
        args=(send, os.getpid(), (job.family, job.instance, list(job.methods), job.config, cache_dir)),
        daemon=True,
    )
    main_thread = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        proc.start()
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, old)
    send.close()
    return proc, recv


def _run_pool(
    jobs: list[Job], writer: ResultsWriter, workers: int, cache_dir: str | None, bar: Progress, retries: int = 1
) -> int:
    """Jobs in worker processes (one fresh interpreter per job), records streamed back and written by the driver.

    A worker that dies mid-job loses only the method it was running: its job is started again
    with the methods not yet recorded, up to ``retries`` times; then those runs count as failed.
    """
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")  # fresh interpreters: no inherited MuJoCo state or threads
    queue = [(j, 0) for j in jobs]
    running: dict[Connection, tuple[BaseProcess, Job, int]] = {}  # recv connection -> (process, job, attempt)
    n = 0
    try:
        while queue or running:
            while queue and len(running) < workers:
                job, attempt = queue.pop(0)
                proc, recv = _start_worker(ctx, job, cache_dir)
                running[recv] = (proc, job, attempt)
            bar.update(running=len(running))
            for recv in cast(list[Connection], wait(list(running))):  # the ready ones of those given
                proc, job, attempt = running[recv]
                try:
                    kind, r = recv.recv()
                except (EOFError, OSError):  # the worker is gone without saying "done"
                    kind, r = "died", None
                if kind == "record":
                    if writer.append(r):
                        n += 1
                        bar.update(done=1)
                    continue
                recv.close()
                proc.join()
                del running[recv]
                if kind == "died":
                    left = [
                        m
                        for m in job.methods
                        if (job.family, job.instance, m, BenchConfig(**job.config).name) not in writer.done
                    ]
                    if left and attempt < retries:
                        queue.append((Job(job.family, job.instance, left, job.config), attempt + 1))
                    elif left:
                        bar.update(failed=len(left))
    finally:
        for proc, _, _ in running.values():  # interrupted: no worker outlives the driver
            proc.kill()
        for proc, _, _ in running.values():
            proc.join()
        bar.update(running=0)
        _stop_resource_tracker()
    return n


def _stop_resource_tracker() -> None:
    """Stop and reap the helper process ``spawn`` starts beside the workers, so the driver leaves none behind."""
    from multiprocessing import resource_tracker

    try:
        # private in 3.11-3.13 (so not in typeshed's stub); it restarts on demand
        resource_tracker._resource_tracker._stop()  # type: ignore[attr-defined]
    except Exception:
        pass


def pending_jobs(
    out_path: Path,
    families: Sequence[str],
    instances: Sequence[int],
    methods: Sequence[str],
    configs: Sequence[BenchConfig],
) -> list[Job]:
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


@holds_results_lock  # one driver per results file: a second bench on the same --out refuses
def run(
    out_path: str | Path,
    families: Sequence[str],
    instances: Sequence[int],
    methods: Sequence[str],
    configs: Sequence[BenchConfig],
    workers: int = 2,
    cache_dir: str | None = ".casco-cache",
    progress: bool = True,
) -> dict:
    """Run every pending job; returns {"jobs", "records", "failed", "wall_time_s"}. Records go to ``out_path``.

    ``workers`` <= 1 runs the jobs in this process; otherwise in that many worker processes,
    which send their records to this process (the only writer) and die with it.
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    jobs = pending_jobs(out_path, families, instances, methods, configs)
    t0 = time.perf_counter()
    bar = Progress(sum(len(j.methods) for j in jobs), progress)
    n = 0
    try:
        if workers <= 1 or len(jobs) <= 1:
            for j in jobs:
                bar.update(running=1)
                rs = run_job(j.family, j.instance, j.methods, j.config, str(out_path), cache_dir)
                n += len(rs)
                bar.update(done=len(rs), running=0)
        else:
            n = _run_pool(jobs, ResultsWriter(out_path), min(workers, len(jobs)), cache_dir, bar)
    finally:
        bar.close()
    return {"jobs": len(jobs), "records": n, "failed": bar.failed, "wall_time_s": time.perf_counter() - t0}
