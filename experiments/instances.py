"""The benchmark instances: layouts of each family kept by rejection, shipped as a table.

The layout generators (:mod:`experiments.scenarios`) draw a scene from a seed; not every draw is
a fair benchmark instance. Instance ``i`` of a family is the ``i``-th layout seed that passes
:func:`verify_layout` in the paper's setting (N = 1200, K = 15, roadmap seed 0, union of the
routes):

- the instance needs contact: Collision-Free finds no path on the roadmap;
- CaSCo solves it: the fastest optimal variant proves an optimal route within the 300 s budget,
  and replaying that route from the initial scene reaches the goal.

Verification runs the planner (seconds per layout), so the accepted seeds are computed once by

    casco-robot bench select --family tabletop shelf --count 20

and shipped in ``experiments/instances.json`` together with every rejected seed and why, so the
table can be audited and regenerated. The roadmap sweep varies the roadmap over instance 0: the
guarantee holds for roadmap seed 0 only, and the sweep reports what other roadmaps give.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from pathlib import Path

from casco_robot.errors import CascoError
from casco_robot.jsondoc import read_json_document, write_json_atomic

TABLE_PATH = Path(__file__).with_name("instances.json")
TABLE_FORMAT = "casco-instances"
TABLE_VERSION = 1
CRITERION = "Collision-Free finds no path; casco_fast returns an optimal route within the budget; its replay reaches the goal"
# The roadmap the shipped table was verified on: the paper's N = 1200, K = 15, roadmap seed 0, with
# the sampling and single pre-grasp goal from before issue #15 (no side-entry samples, no approach
# chains, edge penalties only). Pinned so the table stays reproducible; the planner's defaults have
# moved on (planning.roadmap.RoadmapParams), and a table for them is regenerated with `bench select`.
TABLE_ROADMAP = dict(n_nodes=1200, n_routes=15, seed=0, focus_fraction=0.45, side_fraction=0.0, approach_distance=0.0, corridor_penalty=1.0)
TABLE_GOALS = dict(max_solutions=4, per_pose=2, region=False, yaw_offsets=(0.0, 0.35, -0.35, 0.7, -0.7))


class InstanceError(CascoError):
    """An instance index the shipped table does not cover, or a malformed table."""


def _table_error(file: str, field: str, problem: str) -> InstanceError:
    return InstanceError(f"{file}: field '{field}': {problem}" if field else f"{file}: {problem}")


def load_table(path: Path = TABLE_PATH) -> dict:
    """The instance table, validated (names the file and the field that is wrong)."""
    doc, bad = read_json_document(path, TABLE_FORMAT, TABLE_VERSION, "no instance table; create it with `casco-robot bench select`", _table_error)
    fams = doc.get("families")
    if not isinstance(fams, dict):
        raise bad("families", "must be an object")
    for name, entry in fams.items():
        layouts = entry.get("layouts") if isinstance(entry, dict) else None
        if not isinstance(layouts, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in layouts):
            raise bad(f"families.{name}.layouts", "must be a list of non-negative integers")
    return doc


def layout_seed(family: str, instance: int, table: dict | None = None) -> int:
    """The layout seed of benchmark instance ``instance`` of ``family``."""
    from experiments.scenarios import FAMILIES

    if family not in FAMILIES:
        raise InstanceError(f"unknown family {family!r}; families are {sorted(FAMILIES)}")
    doc = table if table is not None else load_table()
    layouts = doc["families"].get(family, {}).get("layouts", [])
    if not 0 <= int(instance) < len(layouts):
        raise InstanceError(f"{family} instance {instance}: the instance table has {len(layouts)} verified {family} instances "
                            f"(0..{len(layouts) - 1}); extend it with `casco-robot bench select --family {family} --count {int(instance) + 1}`")
    return int(layouts[int(instance)])


def benchmark_instance(family: str, instance: int, table: dict | None = None):
    """Benchmark instance ``instance`` of ``family`` (a Scene), through the verified table."""
    from experiments.scenarios import FAMILIES

    seed = layout_seed(family, instance, table)
    scene = FAMILIES[family](seed)
    scene.metadata["instance"] = int(instance)
    return scene


def table_roadmap_params(n_nodes: int = 1200, n_routes: int = 15, seed: int = 0, workers: int = 1):
    """RoadmapParams with the sampling and goal of the shipped table (TABLE_ROADMAP), at any N, K, seed."""
    from planning.goals import GoalOptions
    from planning.roadmap import RoadmapParams

    fixed = {k: v for k, v in TABLE_ROADMAP.items() if k not in ("n_nodes", "n_routes", "seed")}
    return RoadmapParams(n_nodes=n_nodes, n_routes=n_routes, seed=seed, workers=workers, goals=GoalOptions(**TABLE_GOALS), **fixed)


def verify_layout(family: str, seed: int, cache_dir: str | None = ".casco-cache", budget_s: float = 300.0) -> dict:
    """Check layout ``seed`` of ``family`` against the criterion; returns {"seed", "accepted", "reason", ...}."""
    from experiments.replay import replay_path
    from experiments.runner import scene_risks
    from experiments.scenarios import FAMILIES
    from planning.baselines import run_method
    from planning.planner import Planner, PlannerOptions, planner_search_options

    t0 = time.perf_counter()
    scene = FAMILIES[family](seed)
    risks = scene_risks(scene)
    out = dict(family=family, seed=int(seed), n_objects=len(scene.objects))
    try:
        planner = Planner(scene, risks, PlannerOptions(roadmap=table_roadmap_params(), cache_dir=cache_dir))
    except CascoError as e:
        return out | dict(accepted=False, reason=f"planner setup: {e}", time_s=time.perf_counter() - t0)
    try:
        free = run_method(planner, "collision_free")
        if free.path:
            return out | dict(accepted=False, reason="needs no contact: Collision-Free finds a path", time_s=time.perf_counter() - t0)
        res = run_method(planner, "casco_fast", planner_search_options(time_budget_s=budget_s, batch_size=1))
        out |= dict(status=res.status, risk=None if not res.path else float(res.planned_cost), rollouts=int(res.rollouts), planning_time_s=res.planning_time_s)
        if res.status != "optimal":
            return out | dict(accepted=False, reason=f"CaSCo: {res.status}", time_s=time.perf_counter() - t0)
        rep = replay_path(scene, planner.roadmap.configs, res.path, risks, goals=[int(g) for g in planner.roadmap.goals], options=planner.options.rollout)
        if not rep.success:
            return out | dict(accepted=False, reason=f"CaSCo's route fails in replay: {rep.failure}", time_s=time.perf_counter() - t0)
        return out | dict(accepted=True, reason="", time_s=time.perf_counter() - t0)
    finally:
        planner.close()


def _verify_args(args) -> dict:
    return verify_layout(*args)


def select(family: str, count: int, workers: int = 2, cache_dir: str | None = ".casco-cache", max_seed: int = 200, progress: bool = True) -> dict:
    """The first ``count`` accepted layout seeds of ``family`` (in seed order) and the rejected ones before them."""
    from tqdm import tqdm

    accepted: list[int] = []
    verdicts: dict[int, dict] = {}
    seed = 0
    bar = tqdm(total=count, desc=f"select {family}", unit="instance", disable=not progress)
    ctx = mp.get_context("spawn")
    with ctx.Pool(max(1, workers), maxtasksperchild=1) as pool:
        while len(accepted) < count:
            if seed >= max_seed:
                raise InstanceError(f"{family}: only {len(accepted)} of {count} layouts among seeds 0..{max_seed - 1} pass: {CRITERION}")
            # a batch of at least one seed per worker; verdicts are kept in seed order
            batch = list(range(seed, min(max_seed, seed + max(workers, count - len(accepted)))))
            for v in pool.imap(_verify_args, [(family, s, cache_dir) for s in batch]):
                verdicts[v["seed"]] = v
            seed = batch[-1] + 1
            accepted = [s for s in sorted(verdicts) if verdicts[s]["accepted"]]
            bar.n = min(len(accepted), count)
            bar.refresh()
    bar.close()
    accepted = accepted[:count]
    last = accepted[-1]
    return {
        "layouts": accepted,
        "rejected": {str(s): v["reason"] for s, v in sorted(verdicts.items()) if not v["accepted"] and s < last},
        "verdicts": [verdicts[s] for s in sorted(verdicts) if s <= last],
    }


def write_table(families: dict[str, dict], path: Path = TABLE_PATH) -> Path:
    """Write (or update) the table atomically; families not given keep their entries."""
    doc = {"format": TABLE_FORMAT, "version": TABLE_VERSION, "criterion": CRITERION,
           "setting": {"n_nodes": 1200, "n_routes": 15, "roadmap_seed": 0, "graph": "routes", "budget_s": 300.0}, "families": {}}
    if Path(path).exists():
        doc["families"] = load_table(path)["families"]
    for fam, entry in families.items():
        doc["families"][fam] = {"layouts": entry["layouts"], "rejected": entry["rejected"]}
    write_json_atomic(path, doc, indent=1)
    return Path(path)


def main(argv: list[str] | None = None) -> int:
    """``casco-robot bench select``: verify layouts and write the instance table."""
    p = argparse.ArgumentParser(prog="casco-robot bench select", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", nargs="+", choices=("tabletop", "shelf"), default=["tabletop", "shelf"])
    p.add_argument("--count", type=int, default=20, help="verified instances per family")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--cache-dir", default=".casco-cache")
    p.add_argument("--out", default=str(TABLE_PATH), help="the instance table to write")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.count < 1:
        p.error("--count must be >= 1")
    t0 = time.time()
    chosen = {}
    for fam in a.family:
        chosen[fam] = select(fam, a.count, a.workers, a.cache_dir, progress=not a.quiet)
        tried = len(chosen[fam]["verdicts"])
        print(f"{fam}: {a.count} instances from {tried} layouts tried; rejected {len(chosen[fam]['rejected'])}: "
              + "; ".join(f"{s} ({r})" for s, r in chosen[fam]["rejected"].items()))
    path = write_table(chosen, Path(a.out))
    print(f"instance table: {path} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
