"""The benchmark runner on Ray: every (family, instance, method, configuration) run is one Ray task.

``casco-robot bench ... --executor ray [--address ADDR]`` sends the same runs as the local pool
(:mod:`experiments.runner`) to a running Ray cluster, or to a local Ray instance started for the
run (``--workers`` CPUs) when no address is given. Ray is the optional extra ``cluster``
(``pip install 'casco-robot[cluster]'``); on a cluster every node needs casco-robot installed.

- A task receives plain values only (family name, instance index, method name, the
  configuration dict, the cache directory) and builds the scene from the instance table and the
  planner from the roadmap parameters itself; the roadmap is built on the worker and cached in
  that node's cache directory, so the other methods of the same (instance, configuration) load it.
- A task returns its record; the driver alone appends it to the results file, keyed by
  (family, instance, method, config), never twice. A task whose worker dies is retried by Ray
  (``max_retries``); since a record exists only once a task has returned, a half-done run
  leaves nothing. A run that still fails (its retries spent, or an error in the task) is
  counted as failed and left unrecorded, so the next run of the same command tries it again.
- Tasks are submitted as the cluster has CPUs for them (one CPU per task), so the progress bar's
  "running" is what is running, not what is queued.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

from casco_robot.errors import CascoError
from experiments.records import holds_results_lock
from experiments.runner import BenchConfig, Progress, ResultsWriter, job_records, pending_jobs

INSTALL_HINT = "pip install 'casco-robot[cluster]'"


class RayUnavailable(CascoError):
    """``--executor ray`` without Ray installed, or a cluster that cannot be reached."""


def _import_ray() -> ModuleType:
    try:
        import ray
    except ImportError as e:
        raise RayUnavailable(
            f"--executor ray needs Ray, which is not installed ({e}); install it with: {INSTALL_HINT}"
        ) from None
    return ray


def run_task(family: str, instance: int, method: str, config: dict, cache_dir: str | None) -> list[dict]:
    """One run on a Ray worker: plain values in, its record out (the worker writes no file but the roadmap cache)."""
    return list(job_records(family, instance, [method], config, cache_dir))


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[float]:
    """Ray for the runs inside: the cluster at ``address``, or a local instance of ``num_cpus`` CPUs
    started here and shut down on exit; an instance this process already initialized is reused
    and left running. Yields the start-up time in seconds."""
    ray = _import_ray()
    if ray.is_initialized():
        yield 0.0
        return
    t0 = time.perf_counter()
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise RayUnavailable(
            f"--address {address}: cannot connect to a Ray cluster ({type(e).__name__}: {e}); start one with `ray start --head`"
        ) from None
    try:
        yield time.perf_counter() - t0
    finally:
        ray.shutdown()


def _cpus(ray: ModuleType) -> int:
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


@holds_results_lock  # one driver per results file, as the local runner
def run_ray(
    out_path: str | Path,
    families: Sequence[str],
    instances: Sequence[int],
    methods: Sequence[str],
    configs: Sequence[BenchConfig],
    address: str | None = None,
    num_cpus: int | None = None,
    cache_dir: str | None = ".casco-cache",
    progress: bool = True,
    max_retries: int = 3,
) -> dict:
    """Run every pending run as a Ray task; returns {"jobs", "records", "failed", "errors", "wall_time_s", "startup_s"}.

    With ``address`` None and Ray not yet initialized in this process, a local Ray instance with
    ``num_cpus`` CPUs is started for the run and shut down after it. With Ray already
    initialized (a caller's own ``ray.init``), that instance is used and left running.
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    jobs = pending_jobs(out_path, families, instances, methods, configs)
    # method-major order: the first wave builds distinct roadmaps, the runs after it load them from the cache
    order = {m: i for i, m in enumerate(methods)}
    runs = sorted(((j.family, j.instance, m, j.config) for j in jobs for m in j.methods), key=lambda r: order[r[2]])
    t0 = time.perf_counter()
    if not runs:
        return {"jobs": 0, "records": 0, "failed": 0, "errors": [], "wall_time_s": 0.0, "startup_s": 0.0}
    with ray_session(address, num_cpus) as startup:
        if cache_dir is not None and not address:
            cache_dir = os.path.abspath(cache_dir)  # same machine: the workers share the driver's cache
        out = _run_tasks(runs, out_path, cache_dir, progress, max_retries)
    out.update(jobs=len(runs), wall_time_s=time.perf_counter() - t0, startup_s=startup)
    return out


def _run_tasks(runs: list[tuple], out_path: Path, cache_dir: str | None, progress: bool, max_retries: int) -> dict:
    import ray

    task = ray.remote(num_cpus=1, max_retries=max_retries)(run_task)
    writer = ResultsWriter(out_path)
    bar = Progress(len(runs), progress, desc="bench (ray)")
    queue = list(runs)
    in_flight: dict = {}  # ObjectRef -> run
    errors: list[str] = []
    n = 0
    capacity, checked = _cpus(ray), time.monotonic()
    try:
        while queue or in_flight:
            if time.monotonic() - checked > 10.0:  # nodes may join or leave the cluster during the run
                capacity, checked = _cpus(ray), time.monotonic()
            while queue and len(in_flight) < capacity:
                fam, inst, m, cfg = queue.pop(0)
                in_flight[task.remote(fam, inst, m, cfg, cache_dir)] = (fam, inst, m, cfg)
            bar.update(running=len(in_flight))
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=1.0)
            for ref in ready:
                fam, inst, m, cfg = in_flight.pop(ref)
                try:
                    records = ray.get(ref)
                except ray.exceptions.RayError as e:  # retries spent, or the task itself raised
                    msg = str(e).strip().splitlines()
                    errors.append(
                        f"{fam} {inst} {m} {BenchConfig(**cfg).name}: {type(e).__name__}: {msg[-1] if msg else ''}"
                    )
                    bar.update(failed=1)
                    continue
                for r in records:
                    if writer.append(r):
                        n += 1
                bar.update(done=len(records))
    finally:
        for ref in in_flight:  # interrupted: nothing keeps computing for a driver that is gone
            try:
                ray.cancel(ref, force=True)
            except Exception:
                pass
        bar.update(running=0)
        bar.close()
    return {"records": n, "failed": bar.failed, "errors": errors}
