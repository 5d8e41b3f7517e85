"""The benchmark instances: layout seeds of each family, filtered by method-independent checks.

The layout generators (:mod:`casco_robot.scenarios`) draw a scene from a seed. Instance ``i`` of a
family is the ``i``-th seed, counting from 0, that passes :func:`verify_layout`, whose checks no
planning method takes part in (the paper's "independently sampled instances"):

- the scene is at rest: simulated for 1 s with the arm holding its start configuration, no object
  moves more than 5 mm (nothing interpenetrates, nothing stands on an edge and tips over);
- the goal has a collision-free IK solution (statics and self-collision; movable objects are soft);
- the instance needs contact: Collision-Free (movable objects hard) finds no path on the roadmap
  every method shares (the planner's default roadmap, roadmap seed 0).

Whether CaSCo or any other method solves an instance plays no part: every method's failures are
reported. The accepted seeds are computed by

    casco-robot bench select --family tabletop shelf --count 40

and shipped in ``casco_robot/instances.json`` with every rejected seed and why, so the table can
be audited and regenerated. The roadmap sweep varies the roadmap over instance 0.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any, cast

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.instances import (
    TABLE_FORMAT,
    TABLE_PATH,
    TABLE_VERSION,
    InstanceError,
    load_table,
)
from casco_robot.jsondoc import write_json_atomic
from casco_robot.scenarios import FAMILIES
from casco_robot.scene import Scene
from casco_robot.world import World
from planning.baselines import run_method
from planning.planner import Planner, PlannerOptions
from planning.roadmap import RoadmapParams

CRITERION = "the scene rests (no object moves > 5 mm in 1 s); the goal has a collision-free IK solution; Collision-Free finds no path"
REST_SECONDS = 1.0
REST_TOLERANCE_M = 0.005


def parse_instances(text: str) -> list[int]:
    """Instance indices from the benchmarks' ``--instances`` argument: 'N', 'N-M' or a comma list of
    those ('0-2,5')."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        try:
            out.extend(range(int(a), int(b or a) + 1))
        except ValueError:
            raise SystemExit(f"--instances: {part!r} is not N or N-M") from None
    return out


def scene_rest_motion(scene: Scene, seconds: float = REST_SECONDS) -> tuple[float, str]:
    """Largest object displacement (m) after simulating ``scene`` for ``seconds`` with the arm holding, and whose."""
    import mujoco

    world = World(scene)
    data = world.make_data()
    x0 = world.object_positions(data).copy()
    for _ in range(int(round(seconds / world.model.opt.timestep))):
        mujoco.mj_step(world.model, data)
    d = np.linalg.norm(world.object_positions(data) - x0, axis=1)
    i = int(np.argmax(d))
    return float(d[i]), scene.objects[i].name


def verify_layout(family: str, seed: int, cache_dir: str | None = ".casco-cache") -> dict:
    """Check layout ``seed`` of ``family`` against the method-independent criterion; returns {"seed", "accepted", "reason", ...}."""
    return dict(family=family, seed=int(seed)) | verify_scene(FAMILIES[family](seed), cache_dir)


def verify_scene(scene: Scene, cache_dir: str | None = ".casco-cache") -> dict:
    """The criterion on one scene: {"accepted", "reason", "n_objects", "rest_motion_m", "time_s"}."""
    t0 = time.perf_counter()
    out: dict[str, Any] = dict(n_objects=len(scene.objects))
    motion, who = scene_rest_motion(scene)
    out["rest_motion_m"] = round(motion, 5)
    if motion > REST_TOLERANCE_M:
        return out | dict(
            accepted=False,
            reason=f"not at rest: {who} moves {motion * 1000:.1f} mm in {REST_SECONDS:g} s",
            time_s=time.perf_counter() - t0,
        )
    # Collision-Free ignores risks; the families give every object a level
    risks = np.array([float(cast(int, o.risk_level)) for o in scene.objects])
    try:
        planner = Planner(
            scene, risks, PlannerOptions(roadmap=RoadmapParams(workers=1), cache_dir=cache_dir)
        )  # a pool worker: no nested pool
    except CascoError as e:  # the goal resolution (IK) fails here, before any search
        return out | dict(accepted=False, reason=f"goal: {e}", time_s=time.perf_counter() - t0)
    try:
        free = run_method(planner, "collision_free")
        if free.path:
            return out | dict(
                accepted=False, reason="needs no contact: Collision-Free finds a path", time_s=time.perf_counter() - t0
            )
        return out | dict(accepted=True, reason="", time_s=time.perf_counter() - t0)
    finally:
        planner.close()


def _verify_args(args: tuple[str, int, str | None]) -> dict:
    return verify_layout(*args)


def select(
    family: str,
    count: int,
    workers: int = 2,
    cache_dir: str | None = ".casco-cache",
    max_seed: int = 200,
    progress: bool = True,
) -> dict:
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
                raise InstanceError(
                    f"{family}: only {len(accepted)} of {count} layouts among seeds 0..{max_seed - 1} pass: {CRITERION}"
                )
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
    opt = PlannerOptions()
    doc: dict[str, Any] = {
        "format": TABLE_FORMAT,
        "version": TABLE_VERSION,
        "criterion": CRITERION,
        "setting": {
            "n_nodes": opt.roadmap.n_nodes,
            "n_routes": opt.roadmap.n_routes,
            "roadmap_seed": opt.roadmap.seed,
            "graph": opt.graph,
        },
        "families": {},
    }
    if Path(path).exists():
        doc["families"] = load_table(path)["families"]
    for fam, entry in families.items():
        doc["families"][fam] = {"layouts": entry["layouts"], "rejected": entry["rejected"]}
    write_json_atomic(path, doc, indent=1)
    return Path(path)


def main(argv: list[str] | None = None) -> int:
    """``casco-robot bench select``: verify layouts and write the instance table."""
    p = argparse.ArgumentParser(
        prog="casco-robot bench select", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--family", nargs="+", choices=("tabletop", "shelf"), default=["tabletop", "shelf"])
    p.add_argument("--count", type=int, default=20, help="instances per family")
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
        print(
            f"{fam}: {a.count} instances from {tried} layouts tried; rejected {len(chosen[fam]['rejected'])}: "
            + "; ".join(f"{s} ({r})" for s, r in chosen[fam]["rejected"].items())
        )
    path = write_table(chosen, Path(a.out))
    print(f"instance table: {path} ({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
