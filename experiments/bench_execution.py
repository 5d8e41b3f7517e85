"""Execution benchmark: cost of the 1 kHz trajectory check and speed of the simulated backend.

    python -m experiments.bench_execution [--edges 20] [--objects 8] [--seed 0] [--speed 0.5] [--realtime-edges 1]

Prints the time to validate one edge at 1 kHz, the simulated backend's real-time factor
(simulated seconds per wall second, trajectory plus settle hold) on random edges around the
home configuration of a tabletop scene, and the pacing accuracy of ``realtime=True``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from casco_robot.robot import Q_HOME, Q_MAX, Q_MIN
from casco_robot.scenarios import tabletop
from casco_robot.timing import time_edge
from execution.backend import validate_trajectory
from execution.sim_backend import SimOptions, SimulatedBackend


def _random_targets(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        q = Q_HOME + rng.uniform(-0.4, 0.4, 7)
        out.append(np.clip(q, Q_MIN + 0.05, Q_MAX - 0.05))
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edges", type=int, default=20)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--realtime-edges", type=int, default=1)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    scene = tabletop(seed=args.seed, n_objects=args.objects)
    targets = _random_targets(rng, args.edges)

    backend = SimulatedBackend(scene)
    check_s, sim_s, wall_s, traj_s = [], 0.0, 0.0, 0.0
    for q in targets:
        tr = time_edge(backend.read_joints(), q, args.speed)
        t0 = time.perf_counter()
        validate_trajectory(tr, backend.read_joints())
        check_s.append(time.perf_counter() - t0)
        sim0, t0 = backend.time, time.perf_counter()
        backend.follow(tr)
        wall_s += time.perf_counter() - t0
        sim_s += backend.time - sim0
        traj_s += tr.duration
    results = {
        "edges": args.edges,
        "validate_ms_median": 1e3 * float(np.median(check_s)),
        "trajectory_s": traj_s,
        "simulated_s": sim_s,
        "wall_s": wall_s,
        "realtime_factor": sim_s / wall_s,
    }
    print(f"validate one edge at 1 kHz: median {results['validate_ms_median']:.2f} ms over {args.edges} edges")
    print(
        f"simulated backend ({args.objects} objects): {sim_s:.2f} s simulated ({traj_s:.2f} s of trajectories) in {wall_s:.2f} s wall = {results['realtime_factor']:.1f}x real time"
    )

    if args.realtime_edges > 0:
        rt = SimulatedBackend(scene, SimOptions(realtime=True))
        sim0, t0 = rt.time, time.perf_counter()
        for q in targets[: args.realtime_edges]:
            rt.follow(time_edge(rt.read_joints(), q, args.speed))
        wall, sim = time.perf_counter() - t0, rt.time - sim0
        results["realtime_wall_over_sim"] = wall / sim
        print(f"realtime=True: {sim:.2f} s simulated took {wall:.2f} s wall (ratio {wall / sim:.3f})")
    return results


if __name__ == "__main__":
    main()
