"""Franka control-loop benchmark: a plan with a pushing edge executed on franky-sim through the franky backend.

    python -m experiments.bench_franka [--family tabletop] [--instance 0] [--nodes 200] [--routes 4]
        [--budget 30] [--slowdown 1.0] [--speed 0.5] [--wrist-damping 100] [--rest-timeout 5]

Plans a benchmark instance with a small roadmap (CaSCo, the planner's defaults otherwise), starts
franky-sim on a free loopback address (execution.franky_sim), moves its FR3 to the plan's start
and runs the plan with the executor on :class:`execution.franky_backend.FrankyBackend`, recording
every control cycle. Prints per edge: the law's duration, the wall time of the move, control calls,
missed robot cycles (libfranka's time step above 1 ms), the largest joint command step per cycle,
the largest tracking error (measured against the command sent before), the largest deviation of
franky's command from the project's time law and from the straight segment (its timing aside), the commanded acceleration franky started from, and
the deviation of an offline replica of franky's planner (the ``ruckig`` package, from rest) from
the law; then the same over the run.

franky-sim's world holds only the arm: the pushing edge's contact does not happen there (no
object, no external force), so the edge runs as a free motion; the run is blind (no observer),
so the executor follows the plan open loop. An edge outside the FR3's limits (the plans are made
for the Panda) is refused before anything moves and ends the run with that reason.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

from casco_robot.objectsets import bits
from casco_robot.timing import EdgeTrajectory


def python_loop_cycles(trajectory: EdgeTrajectory, repeats: int = 3) -> np.ndarray:
    """Wall time (s) of each cycle of the pylibfranka backend's Python 1 kHz loop, with a libfranka stand-in
    that answers at once (readOnce returns the state, writeOnce records the time): what the Python side
    of every cycle costs on this machine. pylibfranka itself does not connect to franky-sim."""
    import types

    from execution.franka_backend import FrankaBackend, FrankaOptions

    stamps: list[float] = []
    q = {"q": trajectory.q_start.copy()}

    class Control:
        def readOnce(self) -> tuple[Any, Any]:
            return types.SimpleNamespace(q=list(q["q"])), types.SimpleNamespace(to_sec=lambda: 0.001 if stamps else 0.0)

        def writeOnce(self, command: Any) -> None:
            stamps.append(time.perf_counter())
            q["q"] = np.array(command.q)

    class Robot:
        def __init__(self, address: str, realtime: Any) -> None:
            pass

        def read_once(self) -> Any:
            return types.SimpleNamespace(q=list(q["q"]))

        def start_joint_position_control(self, mode: Any) -> Control:
            return Control()

        def stop(self) -> None:
            pass

    class JointPositions:
        def __init__(self, values: list[float]) -> None:
            self.q, self.motion_finished = values, False

    mod = types.SimpleNamespace(
        RealtimeConfig=types.SimpleNamespace(kEnforce=0, kIgnore=1),
        ControllerMode=types.SimpleNamespace(JointImpedance=0, CartesianImpedance=1),
        Robot=Robot,
        JointPositions=JointPositions,
    )
    fb = FrankaBackend("stand-in", FrankaOptions(realtime="ignore"), module=mod)
    out = []
    for _ in range(repeats):
        q["q"], stamps[:] = trajectory.q_start.copy(), []
        fb.follow(trajectory)
        out.append(np.diff(np.array(stamps)))
    return np.concatenate(out)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--family", default="tabletop", choices=["tabletop", "shelf"])
    ap.add_argument("--instance", type=int, default=0)
    ap.add_argument("--nodes", type=int, default=200, help="roadmap nodes (default 200)")
    ap.add_argument("--routes", type=int, default=4, help="diversified routes (default 4)")
    ap.add_argument("--budget", type=float, default=30.0, help="search time budget (s)")
    ap.add_argument("--slowdown", type=float, default=1.0, help="franky-sim: wall ms per robot cycle, at least")
    ap.add_argument("--speed", type=float, default=0.5, help="the time law's speed factor (the planner's)")
    ap.add_argument("--wrist-damping", type=float, default=None, help="franky-sim: Nms/rad on joints 5-7")
    ap.add_argument("--rest-timeout", type=float, default=5.0, help="wait (s) for franky-sim's commanded state to rest")
    ap.add_argument("--cache-dir", default=".casco-cache")
    args = ap.parse_args(argv)

    from casco_robot.instances import benchmark_instance
    from casco_robot.timing import time_edge
    from execution.executor import ExecutionError, Executor, ExecutorOptions
    from execution.franky_backend import CycleStats, FrankyBackend, FrankyOptions, edge_limits, ruckig_commands
    from execution.franky_sim import FrankySim, available
    from execution.replanning import execution_plan
    from planning.planner import Planner, PlannerOptions, planner_search_options
    from planning.roadmap import RoadmapParams
    from planning.rollout import RolloutOptions
    from risk.report import risks_vector

    if not available():
        print("franky-control and franky-sim are needed: pip install 'casco-robot[test]'", file=sys.stderr)
        raise SystemExit(2)
    scene = benchmark_instance(args.family, args.instance)
    risks = risks_vector(scene)
    options = PlannerOptions(
        roadmap=RoadmapParams(n_nodes=args.nodes, n_routes=args.routes),
        rollout=RolloutOptions(speed_factor=args.speed),
        search=planner_search_options(time_budget_s=args.budget),
        cache_dir=args.cache_dir,
    )
    t0 = time.perf_counter()
    with Planner(scene, risks, options) as planner:
        result = planner.plan()
        if not result.found:
            print(f"no plan for {args.family} {args.instance}: {result.search.status}", file=sys.stderr)
            raise SystemExit(1)
        plan = execution_plan(result)
    plan_s = time.perf_counter() - t0
    pushes = [k for k in range(plan.num_edges) if plan.direct[k]]
    # franky's planner offline (the ruckig package in franky's configuration, from rest): the time law?
    offline = {}
    for k in range(plan.num_edges):
        qa, qb = (plan.vertex_configs[w] for w in plan.edge(k))
        law = time_edge(qa, qb, args.speed)
        commands = ruckig_commands(qa, qb, edge_limits(law, qa))
        offline[plan.edge(k)] = float(np.abs(commands - law.sample((np.arange(len(commands)) + 1) / 1000.0)[0]).max())
    names = scene.object_names
    print(
        f"plan: {args.family} {args.instance}, {plan.num_edges} edges, planned risk {plan.cost:g}, {plan_s:.1f} s;"
        f" pushing edges {[plan.edge(k) for k in pushes]}"
        f" ({', '.join(names[i] for k in pushes for i in bits(plan.direct[k])) or 'none'})"
    )
    print("franky-sim's world has no objects: the pushes run as free motions (no contact, no external force)")

    out: dict = {"plan_edges": plan.num_edges, "pushing_edges": len(pushes), "edges": []}
    from execution.franky_sim import WRIST_DAMPING

    damping = WRIST_DAMPING if args.wrist_damping is None else args.wrist_damping
    with FrankySim(slowdown=args.slowdown, wrist_damping=damping) as sim:
        assert sim.address is not None
        fopt = FrankyOptions(
            realtime="ignore", record_cycles=True, final_tolerance=0.03, rest_timeout=args.rest_timeout
        )
        fb = FrankyBackend(sim.address, fopt)
        out["connect_s"] = fb.connect_time
        print(
            f"franky-sim at {sim.address}; franky connected in {fb.connect_time * 1e3:.1f} ms, robot model {fb.model}"
        )
        q_start = plan.vertex_configs[plan.vertices[0]]
        fb.move_to(q_start, args.speed)
        first = len(fb.cycle_log)
        report = None
        try:
            report = Executor(
                fb, list(map(float, risks)), names, ExecutorOptions(speed_factor=args.speed, start_tolerance=0.03)
            ).run(plan, lambda v, x, z, **kw: None, start_arrangement=scene.arrangement())
            status = report.status
        except ExecutionError as e:
            report, status = e.report, f"fault: {e}"
        load = os.getloadavg()[0]
    print(f"execution: {status}")
    header = (
        f"{'edge':>10} {'push':>4} {'law s':>6} {'wall s':>6} {'calls':>6} {'missed':>6} {'step mrad':>9}"
        f" {'track mrad':>10} {'dev mrad':>8} {'off path':>8} {'start a':>8} {'offline':>8} {'replica':>8}"
    )
    print(header)
    stats = fb.cycle_log[first:]

    def replica(c: CycleStats) -> float:
        """franky's commands against the offline replica started from the commanded state of the motion's
        first cycle under the limits franky was given (nan after missed cycles, where franky extrapolates
        the robot's state)."""
        if c.missed or c.start is None or c.law is None or c.limits is None:
            return float("nan")
        q_d, dq_d, ddq_d = c.start
        mine = ruckig_commands(q_d, c.law.q_end, c.limits, velocity=dq_d, acceleration=ddq_d)
        n = min(len(mine), len(c.commands))
        return float(np.abs(mine[:n] - c.commands[:n]).max()) if n else float("nan")

    # one row per motion: the executed edges in order, each fault's back-off right after its edge
    labels: list[tuple[str, tuple[int, int] | None, Any]] = []
    backed = {r.after_edge for r in report.recoveries if r.back_off_duration > 0} if report is not None else set()
    for rec in report.edges if report is not None else []:
        labels.append(("%d->%d" % rec.edge, rec.edge, rec))
        if rec.index in backed:
            labels.append(("back-off", None, None))
    for (label, edge, rec), c in zip(labels, stats):
        index = [i for i in range(plan.num_edges) if plan.edge(i) == edge]
        push = bool(index and plan.direct[index[0]])
        print(
            f"{label:>10} {'yes' if push else '':>4} {c.duration:6.3f} {c.wall:6.2f} {c.cycles:6d} {c.missed:6d}"
            f" {c.max_step * 1e3:9.2f} {c.max_tracking * 1e3:10.2f} {c.max_deviation * 1e3:8.3f} {c.max_off_path * 1e3:8.3f}"
            f" {c.start_acceleration:8.1e} {offline.get(edge, float('nan')) if edge else float('nan'):8.1e} {replica(c):8.1e}"
        )
        if edge is None:
            continue
        out["edges"].append(
            dict(
                edge=edge,
                fault=rec.fault,
                push=push,
                duration=c.duration,
                wall=c.wall,
                cycles=c.cycles,
                missed=c.missed,
                max_step=c.max_step,
                max_tracking=c.max_tracking,
                max_deviation=c.max_deviation,
                max_off_path=c.max_off_path,
            )
        )
    if stats:
        clean = [c for c in stats if c.missed == 0]
        out.update(
            cycles=sum(c.cycles for c in stats),
            missed=sum(c.missed for c in stats),
            max_step=max(c.max_step for c in stats),
            max_tracking=max(c.max_tracking for c in stats),
            max_deviation=max(c.max_deviation for c in stats),
            max_off_path=max(c.max_off_path for c in stats),
            max_deviation_clean=max((c.max_deviation for c in clean), default=float("nan")),
            law_s=sum(c.duration for c in stats),
            wall_s=sum(c.wall for c in stats),
            load=load,
        )
        print(
            f"all {len(stats)} motions: {out['cycles']} control calls, {out['missed']} missed cycles,"
            f" max command step {out['max_step'] * 1e3:.2f} mrad, max tracking error {out['max_tracking'] * 1e3:.1f} mrad,"
            f" max deviation from the time law {out['max_deviation'] * 1e3:.3f} mrad, from the segment"
            f" {out['max_off_path'] * 1e3:.3f} mrad"
            f" ({out['max_deviation_clean'] * 1e3:.3f} mrad over the {len(clean)} motions without a missed cycle;"
            f" offline replica of franky's planner {max(offline.values()):.1e} rad);"
            f" {out['law_s']:.2f} s of trajectories in {out['wall_s']:.2f} s wall; load average {load:.1f} on {os.cpu_count()} CPUs"
        )

    # the pylibfranka backend's Python loop on the longest edge, for comparison
    def span(i: int) -> float:
        qa, qb = (plan.vertex_configs[w] for w in plan.edge(i))
        return float(np.abs(qb - qa).max())

    longest = max(range(plan.num_edges), key=span)
    qa, qb = (plan.vertex_configs[w] for w in plan.edge(longest))
    law = time_edge(qa, qb, args.speed)
    dt = python_loop_cycles(law)
    out["python_loop"] = dict(
        cycles=int(dt.size),
        median_us=float(np.median(dt) * 1e6),
        p99_us=float(np.percentile(dt, 99) * 1e6),
        max_us=float(dt.max() * 1e6),
        over_1ms=int((dt > 1e-3).sum()),
    )
    pl = out["python_loop"]
    print(
        f"pylibfranka backend's Python loop (stand-in libfranka answering at once, edge {plan.edge(longest)} x3):"
        f" {pl['cycles']} cycles, per cycle median {pl['median_us']:.0f} us, 99th percentile {pl['p99_us']:.0f} us,"
        f" max {pl['max_us']:.0f} us, {pl['over_1ms']} cycles over 1 ms"
    )
    return out


if __name__ == "__main__":
    main()
