"""Benchmark of the roadmap: static collision checks per second, build time of N = 1200 / K = 15, cache load time.

Usage: python -m experiments.bench_roadmap [--nodes 1200] [--routes 15] [--scenes tabletop,shelf] [--workers 1,2]

If the ``ompl`` Python package is importable, OMPL's PRM is built in the same run with the same
node count, neighbour count and this project's collision checker (state validity and a motion
validator that certifies each edge like ours), and both times are printed side by side.
Wall times on a shared machine include waiting for the CPU; CPU times are printed too.
"""

from __future__ import annotations

import argparse
import gc
import statistics
import tempfile
import time
from typing import Any

import numpy as np

from casco_robot.scenarios import shelf_instance as shelf
from casco_robot.scenarios import tabletop
from casco_robot.scene import Scene
from planning.collision import MujocoStaticChecker, StaticCollisionChecker
from planning.roadmap import Roadmap, RoadmapParams, build_roadmap, cache_path, clutter_region, load_or_build

SCENES = {"tabletop": lambda seed: tabletop(seed, 10), "shelf": lambda seed: shelf(seed, 8)}


class _Clock:
    wall: float
    cpu: float

    def __enter__(self) -> _Clock:
        self.wall, self.cpu = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.wall, time.process_time() - self.cpu


def bench_checks(scene: Scene, n: int = 20000, n_ref: int = 2000, seed: int = 0) -> dict[str, tuple[float, float]]:
    """Collision checks per second: our batched sphere checker vs MuJoCo (statics) and pinocchio (self) one at a time."""
    checker = StaticCollisionChecker(scene)
    ref = MujocoStaticChecker(scene)
    Q = np.random.default_rng(seed).uniform(checker.q_min, checker.q_max, (n, 7))
    D = np.random.default_rng(seed + 1).normal(0.0, 0.5, Q.shape)
    out: dict[str, tuple[float, float]] = {}
    with _Clock() as c:
        checker.config_free(Q)
    out["batched clearance (statics + self)"] = (n / c.wall, n / c.cpu)
    with _Clock() as c:
        checker.safe_steps(Q, D)
    out["batched safe step (statics + self, edge checks)"] = (n / c.wall, n / c.cpu)
    Qr = Q[:n_ref]
    with _Clock() as c:
        for q in Qr:
            ref.static_collision(q)
    out["MuJoCo mj_collision, statics only, per config"] = (n_ref / c.wall, n_ref / c.cpu)
    with _Clock() as c:
        for q in Qr:
            ref.robot.self_collision(q)
    out["pinocchio/coal self-collision, per config"] = (n_ref / c.wall, n_ref / c.cpu)
    with _Clock() as c:
        for q in Qr:
            checker.is_free(q)
    out["sphere checker one config per call"] = (n_ref / c.wall, n_ref / c.cpu)
    return out


def bench_build(scene: Scene, params: RoadmapParams, cache_dir: str) -> dict[str, Any]:
    with _Clock() as c:
        rm = build_roadmap(scene, params, progress=False)
    path = rm.save(cache_path(cache_dir, rm.key))
    loads: list[float] = []
    loads_key: list[float] = []
    for _ in range(5):
        t = time.perf_counter()
        Roadmap.load(path, expected_key=rm.key)
        loads.append(time.perf_counter() - t)
        t = time.perf_counter()
        back = load_or_build(scene, params, cache_dir=cache_dir, progress=False)
        loads_key.append(time.perf_counter() - t)
    assert back.routes == rm.routes
    return {
        "roadmap": rm,
        "wall": c.wall,
        "cpu": c.cpu,
        "load": statistics.median(loads),
        "load_or_build": statistics.median(loads_key),
        "bytes": path.stat().st_size,
    }


def bench_ompl(scene: Scene, params: RoadmapParams, timeout: float) -> dict[str, Any] | None:
    """OMPL PRM with the same node count and k, using our checker for states and edges; None if ompl is missing."""
    try:
        from ompl import base as ob
        from ompl import geometric as og
    except ImportError:
        return None
    checker = StaticCollisionChecker(scene, options=params.collision)
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for i in range(7):
        bounds.setLow(i, float(checker.q_min[i]))
        bounds.setHigh(i, float(checker.q_max[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def vec(s: Any) -> np.ndarray:
        return np.array([s[i] for i in range(7)])

    si.setStateValidityChecker(lambda s: checker.is_free(vec(s)))

    class CertifiedMotion(ob.MotionValidator):
        def checkMotion(self, s1: Any, s2: Any, *rest: Any) -> bool:
            return bool(checker.edges_free(vec(s1)[None], vec(s2)[None])[0])

    mv = CertifiedMotion(si)
    si.setMotionValidator(mv)
    si.setup()
    pdef = ob.ProblemDefinition(si)
    planner = og.PRM(si)
    planner.setProblemDefinition(pdef)
    planner.setMaxNearestNeighbors(params.k_neighbors)
    planner.setup()
    start = time.perf_counter()
    with _Clock() as c:
        planner.constructRoadmap(
            ob.PlannerTerminationCondition(
                lambda: planner.milestoneCount() >= params.n_nodes or time.perf_counter() - start > timeout  # noqa: F821
            )
        )
    out = {
        "wall": c.wall,
        "cpu": c.cpu,
        "milestones": planner.milestoneCount(),
        "edges": planner.edgeCount(),
        "timed_out": planner.milestoneCount() < params.n_nodes,
    }
    del planner, pdef, mv, si, space, bounds
    gc.collect()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=1200)
    ap.add_argument("--routes", type=int, default=15)
    ap.add_argument("--k", type=int, default=15)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenes", default="tabletop,shelf")
    ap.add_argument("--workers", default="1,2", help="comma-separated process counts for edge checking")
    ap.add_argument("--no-ompl", action="store_true")
    ap.add_argument("--ompl-timeout", type=float, default=300.0)
    ap.add_argument(
        "--check-samples", type=int, default=20000, help="random configurations for the checks/s measurement"
    )
    args = ap.parse_args(argv)

    print(f"roadmap benchmark: N = {args.nodes} nodes, K = {args.routes} routes, k = {args.k}")
    print("\nstatic collision checks per second (tabletop scene, random configurations; wall / CPU):")
    for name, (w, c) in bench_checks(
        SCENES["tabletop"](args.seed), n=args.check_samples, n_ref=max(1, args.check_samples // 10)
    ).items():
        print(f"  {name:<50s} {w:>10.0f} /s   {c:>10.0f} /s CPU")

    ompl_missing = False
    with tempfile.TemporaryDirectory() as cache_dir:
        for scene_name in args.scenes.split(","):
            scene = SCENES[scene_name](args.seed)
            print(
                f"\n{scene_name} ({len(scene.statics)} statics with {sum(len(s.shapes) for s in scene.statics)} shapes, {len(scene.objects)} objects):"
            )
            builds: dict[int, dict[str, Any]] = {}
            for workers in [int(w) for w in args.workers.split(",")]:
                params = RoadmapParams(
                    n_nodes=args.nodes, n_routes=args.routes, k_neighbors=args.k, seed=args.seed, workers=workers
                )
                r = bench_build(scene, params, cache_dir)
                rm, st = r["roadmap"], r["roadmap"].stats
                builds[workers] = r
                region = clutter_region(scene, params)
                assert region is not None, "the benchmark scenes have clutter"
                tcp = StaticCollisionChecker(scene).kin.tcp_poses(rm.configs)[:, :3, 3]
                in_region = np.all((tcp >= region[0]) & (tcp <= region[1]), axis=1)
                via = sum(bool(in_region[r_[1:-1]].any()) for r_ in rm.routes)
                print(
                    f"  build, {workers} process(es): {r['wall']:.2f} s wall ({r['cpu']:.2f} s CPU in the main process) | "
                    f"{rm.num_vertices} vertices, {rm.num_edges} edges of {st['candidate_edges']} candidates, "
                    f"{st['edge_checks']} edge checks, {len(rm.routes)} routes (lengths {min(map(len, rm.routes))}-{max(map(len, rm.routes))} vertices, "
                    f"{len(set().union(*map(set, rm.routes)))} distinct vertices)"
                )
                print("    stages: " + ", ".join(f"{k[5:]} {v:.2f} s" for k, v in st.items() if k.startswith("time_")))
                print(
                    f"    {in_region.mean() * 100:.0f}% of vertices have their TCP in the clutter region; {via} of {len(rm.routes)} routes pass through it (an inner vertex there)"
                )
            print(
                f"  load from cache: {r['load'] * 1e3:.1f} ms (Roadmap.load), {r['load_or_build'] * 1e3:.1f} ms (load_or_build incl. key), file {r['bytes'] / 1e6:.2f} MB"
            )
            if not args.no_ompl:
                params1 = RoadmapParams(n_nodes=args.nodes, n_routes=args.routes, k_neighbors=args.k, seed=args.seed)
                o = bench_ompl(scene, params1, args.ompl_timeout)
                if o is None:
                    ompl_missing = True
                    print("  OMPL PRM: unavailable (the ompl package is not importable)")
                else:
                    w_best = min(builds, key=lambda w: builds[w]["wall"])
                    print(
                        f"  OMPL PRM (same checker, k = {args.k}): {o['wall']:.2f} s wall ({o['cpu']:.2f} s CPU) for {o['milestones']} milestones, {o['edges']} edges"
                        + (" [stopped at the timeout]" if o["timed_out"] else "")
                        + f"  vs  casco roadmap {builds[w_best]['wall']:.2f} s wall ({w_best} process(es))"
                    )
    if ompl_missing:
        print(
            "\nOMPL comparison skipped: pip install ompl (in a separate environment) and put it on PYTHONPATH to include it."
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
