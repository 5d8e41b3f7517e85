"""Rollout benchmark: raw physics speed, transition-model speed, batching, shortcut cost.

    python -m experiments.bench_rollouts [--edges N] [--seed S] [--objects M]

Prints: raw ``mj_step`` steps/s of the world model (10-object tabletop, robot holding still);
rollout steps/s through the transition model (physics steps / wall time inside rollouts);
rollouts/s with 1 and 2 rollout threads on the same queries; mean rollout wall time; mean
shortcut test time and the fraction of edges the shortcut serves.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection

import numpy as np

from casco_robot.errors import IKError
from casco_robot.robot import Q_HOME, IKOptions, default_robot
from casco_robot.scenarios import tabletop
from casco_robot.scene import Arrangement, Scene
from casco_robot.world import World
from planning.rollout import MujocoTransitionModel, RolloutOptions
from planning.transition import Transition

Query = tuple[Arrangement, tuple[int, int]]  # (X, edge)


def tcp_down_yaw(p: Sequence[float], yaw: float) -> np.ndarray:
    """TCP pose pointing down at ``p`` with the hand turned by ``yaw`` about the vertical."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = p
    return T


def random_edges(
    scene: Scene, n_vertices: int = 120, n_edges: int = 500, seed: int = 0, max_tcp_step: float = 0.15
) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Random short edges among and above a tabletop's objects: vertices are IK configurations of a
    downward TCP at x in [0.35, 0.8], y in [-0.3, 0.3], z in [0.02, 0.25] (collision-free with the
    statics along the whole edge); edges join vertices whose TCPs are at most ``max_tcp_step`` apart.
    Returns (vertex_configs (N, 7), edges [(u, v), ...])."""
    import mujoco

    rng = np.random.default_rng(seed)
    rob = default_robot()
    world = World(scene)
    m, d = world.model, mujoco.MjData(world.model)
    robot_geoms = np.nonzero(world.geom_is_robot)[0]
    static_geoms = np.nonzero(world.geom_is_static)[0]

    def static_clear(q: np.ndarray) -> bool:
        d.qpos[world.arm_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        return all(
            mujoco.mj_geomDistance(m, d, int(g), int(s), 0.01, None) > 0.005 for g in robot_geoms for s in static_geoms
        )

    opts = IKOptions(seeds=4, rng_seed=seed)
    configs: list[np.ndarray] = []
    tcps: list[tuple[float, float, float]] = []
    while len(configs) < n_vertices:
        p = (rng.uniform(0.35, 0.8), rng.uniform(-0.3, 0.3), rng.uniform(0.02, 0.25))
        try:
            q = rob.ik(
                tcp_down_yaw(p, rng.uniform(-np.pi / 2, np.pi / 2)), seeds=[Q_HOME], options=opts, accept=static_clear
            )
        except IKError:
            continue
        configs.append(q)
        tcps.append(p)
    V = np.array(configs)
    P = np.array(tcps)
    pairs = [
        (i, j)
        for i in range(n_vertices)
        for j in range(n_vertices)
        if i != j and np.linalg.norm(P[i] - P[j]) < max_tcp_step
    ]
    rng.shuffle(pairs)
    edges: list[tuple[int, int]] = []
    for u, v in pairs:
        if len(edges) >= n_edges:
            break
        if all(static_clear(V[u] + s * (V[v] - V[u])) for s in np.linspace(0.0, 1.0, 9)[1:-1]):
            edges.append((int(u), int(v)))
    return V, edges


def raw_steps_per_second(scene: Scene, steps: int = 4000) -> tuple[float, float]:
    """Bare ``mj_step`` of the world model, robot holding still: (steps per wall s, steps per CPU s)."""
    import mujoco

    world = World(scene)
    d = world.make_data()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        mujoco.mj_step(world.model, d)
    return steps / (time.perf_counter() - t), steps / (time.process_time() - c)


def _edge_controls(model: MujocoTransitionModel, e: tuple[int, int]) -> np.ndarray:
    """The per-step actuator targets of edge ``e``'s timed trajectory (prepared on first use)."""
    ed = model._edge(e)
    if ed.ctrl is None:
        model._trajectory(ed)
    assert ed.ctrl is not None, "_trajectory prepares the controls"
    return ed.ctrl


def replay_steps_per_second(
    model: MujocoTransitionModel, queries: list[Query], steps_per_query: list[int]
) -> tuple[float, float]:
    """Bare ``mj_step`` replaying exactly the rollouts' control sequences, step counts and step sizes
    (the settle phase's coarser step from the same step on: same model, same states, same contacts, no
    checks): the fair physics-only baseline of the transition model's hot loop. ``model`` must run
    without the free-prefix skip (the replay starts every rollout at the edge's first step)."""
    import mujoco

    m, d = model.model, model.data
    n_obj = model.num_objects
    setup = model.setup
    dt, settle_dt = setup.dt, setup.settle_dt
    noslip, settle_noslip = setup.noslip, model.options.settle_noslip_iterations
    t, c = time.perf_counter(), time.process_time()
    for (x, e), n in zip(queries, steps_per_query):
        ed_ctrl = _edge_controls(model, e)
        ed = model._edge(e)
        m.opt.timestep, m.opt.noslip_iterations = dt, noslip
        mujoco.mj_resetData(m, d)
        d.qpos[:7] = ed.configs[0]
        d.ctrl[:7] = ed.configs[0]
        ob = d.qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)
        ob[:, :3], ob[:, 3:] = x.positions, x.quaternions
        nt = len(ed_ctrl)
        switch = nt + setup.switch_steps if setup.settle_phase else -1
        for k in range(n):
            if k < nt:
                d.ctrl[:] = ed_ctrl[k]
            elif k == nt:
                d.ctrl[:] = ed.q_end
            if k == switch:
                m.opt.timestep, m.opt.noslip_iterations = settle_dt, settle_noslip
            mujoco.mj_step(m, d)
    m.opt.timestep, m.opt.noslip_iterations = dt, noslip
    total = sum(steps_per_query)
    return total / (time.perf_counter() - t), total / (time.process_time() - c)


def _raw_child(scene: Scene, steps: int, conn: Connection) -> None:
    wall, _ = raw_steps_per_second(scene, steps)
    conn.send_bytes(repr(wall).encode())
    conn.close()


def parallel_ceiling(scene: Scene, steps: int = 6000) -> float:
    """Aggregate bare ``mj_step`` rate of two independent forked processes over that of one: what the
    machine offers two workers right now (2.0 on two free cores; less when other work competes)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")

    def run(n: int) -> float:
        pipes = [ctx.Pipe(duplex=False) for _ in range(n)]
        procs = [ctx.Process(target=_raw_child, args=(scene, steps, w)) for _, w in pipes]
        for p in procs:
            p.start()
        rates = [float(r.recv_bytes().decode()) for r, _ in pipes]
        for p in procs:
            p.join()
        return sum(rates)

    return run(2) / run(1)


def threaded_rollout_rates(model: MujocoTransitionModel, queries: list[Query], nstep: int = 600) -> dict[int, float]:
    """For comparison with the transition model's threads: MuJoCo's threaded ``mujoco.rollout`` on the same edges as
    fixed-length open-loop rollouts (trajectory then hold, ``nstep`` steps, no early stop, no checks).
    Returns physics steps per wall second for 1 and 2 threads."""
    import mujoco
    from mujoco import rollout

    m = model.model
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    ctrl = np.zeros((len(queries), nstep, m.nu))
    init = np.zeros((len(queries), mujoco.mj_stateSize(m, spec)))
    for i, (x, e) in enumerate(queries):
        ed_ctrl = _edge_controls(model, e)
        ed = model._edge(e)
        n = min(len(ed_ctrl), nstep)
        ctrl[i, :n] = ed_ctrl[:n]
        ctrl[i, n:] = ed.q_end
        mujoco.mj_resetData(m, d)
        d.qpos[:7] = ed.configs[0]
        model.world.set_arrangement(d, x)
        mujoco.mj_getState(m, d, init[i], spec)
    rates = {}
    for threads in (1, 2):
        datas = [mujoco.MjData(m) for _ in range(threads)]
        rollout.rollout(m, datas, init[:threads], ctrl[:threads])
        t = time.perf_counter()
        rollout.rollout(m, datas, init, ctrl)
        rates[threads] = len(queries) * nstep / (time.perf_counter() - t)
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_rollouts", description=__doc__.splitlines()[0])
    ap.add_argument("--edges", type=int, default=120, help="random edges to evaluate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--objects", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3, help="alternating model/replay rounds of the steps/s ratio")
    args = ap.parse_args(argv)

    scene = tabletop(seed=args.seed, n_objects=args.objects)
    print(f"scene {scene.name}: {args.objects} objects")
    raw, raw_cpu = raw_steps_per_second(scene)
    print(f"raw mj_step (robot holding, objects resting): {raw:,.0f} steps/s wall, {raw_cpu:,.0f} steps/CPU-s")
    print(
        f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (wall figures shrink when other processes compete)"
    )

    t = time.perf_counter()
    V, edges = random_edges(scene, n_edges=args.edges, seed=args.seed)
    print(f"{len(edges)} random edges among {len(V)} IK vertices ({time.perf_counter() - t:.1f} s to generate)")
    x0 = scene.arrangement()
    _shortcut_cost(scene, V, edges, x0)
    queries = [(x0, e) for e in edges]
    one, serial = _model_vs_replay(scene, V, queries, args.repeats, raw_cpu)
    skipped, wall_s, cpu_s = _free_prefix_skip(scene, V, queries, serial)
    _two_threads(scene, V, queries, skipped, wall_s, cpu_s, one)
    s1 = one.stats
    print(
        f"max free-arm deviation seen: {s1.max_free_deviation * 1e3:.3f} mm (bound {one.options.free_deviation * 1e3:.1f} mm)"
    )
    return 0


def _shortcut_cost(scene: Scene, V: np.ndarray, edges: list[tuple[int, int]], x0: Arrangement) -> None:
    """Shortcut cost and coverage (edge preparation excluded: trajectories are cached per edge)."""
    tm = MujocoTransitionModel(scene, V, RolloutOptions())
    t = time.perf_counter()
    for e in edges:
        tm._edge(e)
    prep = (time.perf_counter() - t) / len(edges)
    t = time.perf_counter()
    for e in edges:
        tm._trajectory(tm._edge(e))
    prep_traj = (time.perf_counter() - t) / len(edges)
    served = sum(tm._shortcut_free(x0, tm._edge(e)) for e in edges)
    st = tm.stats
    print(
        f"edge preparation, cached per edge: sweep samples {prep * 1e3:.2f} ms; time law + feed-forward (first rollout only) {prep_traj * 1e3:.2f} ms"
    )
    print(
        f"shortcut: {st.shortcut_time / st.shortcut_checks * 1e3:.3f} ms/test, serves {served}/{len(edges)} = {served / len(edges):.1%} of edges"
    )


def _model_vs_replay(
    scene: Scene, V: np.ndarray, queries: list[Query], repeats: int, raw_cpu: float
) -> tuple[MujocoTransitionModel, list[Transition]]:
    """Rollouts through the transition model, one process, against a bare replay of the same steps; the model
    (its stats those of the last round) and its transitions."""
    # The full physics from the edge's first step, so the bare replay below steps exactly the same
    # states (the free-prefix skip is measured after).
    one = MujocoTransitionModel(scene, V, RolloutOptions(shortcut=False, skip_free_prefix=False))
    for _x, e in queries:
        one._trajectory(one._edge(e))
    # Model and bare replay alternate, ``--repeats`` rounds on the same rollouts: a burst of load on a
    # shared machine then shows as a spread between rounds instead of biasing one side of the ratio.
    ratios, model_rates, replay_rates = [], [], []
    for _ in range(repeats):
        one.stats = type(one.stats)()
        steps, serial = [], []
        t = time.perf_counter()
        for x, e in queries:
            s0 = one.stats.physics_steps
            serial.append(one.simulate(x, e))
            steps.append(one.stats.physics_steps - s0)
        wall1 = time.perf_counter() - t
        s1 = one.stats
        rep, rep_cpu = replay_steps_per_second(one, queries, steps)
        model_cpu = s1.physics_steps / s1.simulation_cpu_time
        ratios.append(model_cpu / rep_cpu)
        model_rates.append(model_cpu)
        replay_rates.append(rep_cpu)
    model_wall = s1.physics_steps / s1.simulation_time
    med = sorted(range(len(ratios)), key=lambda k: ratios[k])[len(ratios) // 2]
    print(
        f"bare mj_step replaying the same rollouts (same steps, step sizes and states): {rep:,.0f} steps/s wall, "
        f"{replay_rates[med]:,.0f} steps/CPU-s"
    )
    print(
        f"transition model: {model_wall:,.0f} steps/s wall, {model_rates[med]:,.0f} steps/CPU-s inside rollouts = "
        f"{ratios[med]:.2f} of the bare replay (median of {len(ratios)} alternating rounds, range "
        f"{min(ratios):.2f}-{max(ratios):.2f}), {model_rates[med] / raw_cpu:.2f} of raw resting (CPU-time ratios)"
    )
    # where the steps are: a few long contact-heavy rollouts carry most of them
    order = np.argsort(steps)[::-1]
    top = max(1, len(steps) // 10)
    print(
        f"steps per rollout: median {int(np.median(steps))}, the longest 10 % of the rollouts carry "
        f"{sum(steps[i] for i in order[:top]) / max(sum(steps), 1):.0%} of the steps; settle phase "
        f"{s1.settle_steps / max(s1.physics_steps, 1):.0%} of the steps"
    )
    print(
        f"mean rollout: {wall1 / len(queries) * 1e3:.1f} ms wall, {s1.simulation_cpu_time / len(queries) * 1e3:.1f} ms CPU, "
        f"{s1.physics_steps / len(queries):.0f} steps ({s1.physics_steps / len(queries) * one.setup.dt:.2f} s simulated)"
    )
    fails = {k: v for k, v in sorted(s1.failures.items())}
    displaced = sum(tr.ok and tr.displaced != 0 for tr in serial)
    print(
        f"outcomes: {displaced} displace something, {sum(tr.ok and tr.displaced == 0 for tr in serial)} displace nothing, failures {fails}"
    )
    print(
        f"1 worker (in process): {len(queries) / wall1:.2f} rollouts/s wall, {len(queries) / s1.simulation_cpu_time:.2f} rollouts/CPU-s"
    )
    return one, serial


def _free_prefix_skip(
    scene: Scene, V: np.ndarray, queries: list[Query], serial: list[Transition]
) -> tuple[list[Transition], float, float]:
    """The same rollouts with the free-prefix skip (the default) against the full ones; its transitions, wall
    time and CPU time inside rollouts."""
    skip = MujocoTransitionModel(scene, V, RolloutOptions(shortcut=False))
    for _x, e in queries:
        skip._trajectory(skip._edge(e))
    t = time.perf_counter()
    skipped = [skip.simulate(x, e) for x, e in queries]
    wall_s = time.perf_counter() - t
    ss = skip.stats
    agree = sum((a.direct, a.cascade, a.failure) == (b.direct, b.cascade, b.failure) for a, b in zip(serial, skipped))
    print(
        f"with the free-prefix skip (default): mean rollout {wall_s / len(queries) * 1e3:.1f} ms wall, {ss.physics_steps / len(queries):.0f} steps "
        f"({ss.skipped_steps / (ss.physics_steps + ss.skipped_steps):.0%} of the steps skipped), {len(queries) / wall_s:.2f} rollouts/s; "
        f"same sets and failure as the full rollout on {agree}/{len(queries)} edges"
    )
    return skipped, wall_s, ss.simulation_cpu_time


def _two_threads(
    scene: Scene,
    V: np.ndarray,
    queries: list[Query],
    skipped: list[Transition],
    wall_s: float,
    cpu_s: float,
    one: MujocoTransitionModel,
) -> None:
    """Two rollout threads on the same queries against one (``wall_s``, ``cpu_s``: the one-thread run with the
    skip), the machine's parallel ceiling, and MuJoCo's own threaded rollouts for comparison."""
    ceiling = parallel_ceiling(scene)
    print(f"parallel ceiling now: two independent bare mj_step processes run {ceiling:.2f}x one")
    with MujocoTransitionModel(scene, V, RolloutOptions(shortcut=False, workers=2)) as two:
        for _x, e in queries:
            two._trajectory(two._edge(e))
        two.simulate_batch(queries[:2])  # start the thread (its model copy) outside the timing
        t = time.perf_counter()
        batch = two.simulate_batch(queries)
        wall2 = time.perf_counter() - t
    cpu2 = two.stats.simulation_cpu_time
    same = all(
        (a.direct, a.cascade, a.failure) == (b.direct, b.cascade, b.failure)
        and (a.arrangement is None or (b.arrangement is not None and a.arrangement.key == b.arrangement.key))
        for a, b in zip(skipped, batch)
    )
    print(
        f"2 threads (simulate_batch): {len(queries) / wall2:.2f} rollouts/s wall = {wall_s / wall2:.2f}x one (identical results: {same}); "
        f"the threads got {cpu2 / wall2:.2f} CPUs on average (1 thread got {cpu_s / wall_s:.2f})"
    )
    rates = threaded_rollout_rates(one, queries[: min(len(queries), 32)])
    print(
        f"mujoco.rollout threads (fixed-length open loop, same edges): {rates[1]:,.0f} steps/s with 1 thread, "
        f"{rates[2]:,.0f} with 2 = {rates[2] / rates[1]:.2f}x"
    )


if __name__ == "__main__":
    raise SystemExit(main())
