"""Node sampling of the roadmap (planning/roadmap.py, step 2 of ``build_roadmap``).

All nodes are collision-free and reproducible from the roadmap's seed: uniform samples in the
joint limits, samples with the TCP in the clutter region (``clutter_region``), Gaussian
perturbations of the goal configurations, and side-entry samples: task-space hand poses between the
support and the clutter tops approaching sideways (``side_poses``), turned into configurations by a
short IK from the nearest goal configuration.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from casco_robot.scene import Scene
from planning.collision import StaticCollisionChecker
from planning.roadmap_params import RoadmapError, RoadmapParams


def clutter_region(scene: Scene, params: RoadmapParams) -> tuple[np.ndarray, np.ndarray] | None:
    """Axis-aligned box (lower, upper) in the robot base frame where reaching through clutter happens, or None."""
    if not scene.objects:
        return None
    T_inv = np.linalg.inv(scene.robot_base.matrix())
    parts = []
    for o in scene.objects:
        T = T_inv @ o.pose.matrix()
        parts.append(o.local_vertices() @ T[:3, :3].T + T[:3, 3])
    pts = np.concatenate(parts)
    lo, hi = pts.min(0), pts.max(0)
    m = params.focus_margin
    return np.array([lo[0] - m, lo[1] - m, lo[2]]), np.array([hi[0] + m, hi[1] + m, hi[2] + params.focus_height])


def sample_nodes(
    checker: StaticCollisionChecker, scene: Scene, params: RoadmapParams, goal_q: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, dict]:
    """``params.n_nodes`` collision-free nodes (uniform, clutter-region, around-goal and side-entry
    samples, in that order) and the sampling counters of ``Roadmap.stats`` (without the "nodes_" prefix)."""
    q_min, q_max = checker.q_min, checker.q_max
    n = params.n_nodes
    n_goal = int(round(params.goal_fraction * n)) if len(goal_q) else 0
    region = clutter_region(scene, params)
    n_focus = int(round(params.focus_fraction * n)) if region is not None else 0
    n_side = int(round(params.side_fraction * n)) if region is not None and len(goal_q) else 0
    n_uniform = n - n_goal - n_focus - n_side
    batch = 4096
    drawn = 0

    def collect(count: int, propose: Callable[[], np.ndarray], max_draws: int) -> np.ndarray:
        nonlocal drawn
        got: list[np.ndarray] = []
        total = 0
        draws = 0
        while total < count:
            if draws > max_draws:
                raise RoadmapError(
                    f"node sampling: only {total} of {count} free samples after {draws} draws (scene too cluttered or region unreachable)"
                )
            Q = propose()
            draws += len(Q)
            Q = Q[checker.config_free(Q)]
            got.append(Q)
            total += len(Q)
        drawn += draws
        return np.concatenate(got)[:count]

    def uniform() -> np.ndarray:
        return rng.uniform(q_min, q_max, (batch, 7))

    box_lo, box_hi = region if region is not None else (np.full(3, np.inf), np.full(3, -np.inf))  # None: n_focus = 0

    def focused() -> np.ndarray:
        Q = rng.uniform(q_min, q_max, (batch * 4, 7))
        T = checker.kin.tcp_poses(Q)
        p, z = T[:, :3, 3], T[:, :3, 2]
        inside = np.all((p >= box_lo) & (p <= box_hi), axis=1) & (z[:, 2] <= params.focus_up_max)
        return Q[inside]

    def around_goal() -> np.ndarray:
        g = goal_q[rng.integers(len(goal_q), size=batch)]
        return np.clip(g + rng.normal(0.0, params.goal_sigma, g.shape), q_min, q_max)

    parts = [collect(n_uniform, uniform, 200 * n + 10**5)]
    if n_focus:
        parts.append(collect(n_focus, focused, 20000 * n_focus + 10**6))
    if n_goal:
        parts.append(collect(n_goal, around_goal, 200 * n_goal + 10**5))
    side_stats = {"side": 0}
    if n_side:
        side, side_stats = _side_samples(checker, scene, params, goal_q, n_side, rng)
        parts.append(side)
        if len(side) < n_side:  # IK may fall short: the remainder is uniform
            n_uniform += n_side - len(side)
            parts.append(collect(n_side - len(side), uniform, 200 * n + 10**5))
    return np.concatenate(parts), {
        "uniform": n_uniform,
        "focused": n_focus,
        "around_goal": n_goal,
        "drawn": drawn,
        **side_stats,
    }


def side_poses(scene: Scene, params: RoadmapParams, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count,4,4) TCP poses (robot base frame) for reaching through the clutter from the side.

    Position: uniform over the objects' footprint (grown by ``focus_margin``), height between the
    support (the lowest object bottom) and the highest object top. Orientation: approach axis (TCP
    z) horizontal within ``side_yaw_spread`` of the radial direction from the base, tilted down by
    up to ``side_tilt``; the fingers close horizontally, so the hand is flat and slides between
    objects instead of resting on them."""
    T_inv = np.linalg.inv(scene.robot_base.matrix())
    pts = np.concatenate(
        [
            o.local_vertices() @ (T_inv @ o.pose.matrix())[:3, :3].T + (T_inv @ o.pose.matrix())[:3, 3]
            for o in scene.objects
        ]
    )
    lo, hi = pts.min(0), pts.max(0)
    m = params.focus_margin
    p = rng.uniform([lo[0] - m, lo[1] - m, lo[2]], [hi[0] + m, hi[1], hi[2]], (count, 3))
    p[:, 1] = rng.uniform(lo[1] - m, hi[1] + m, count)
    yaw = np.arctan2(p[:, 1], p[:, 0]) + rng.uniform(-params.side_yaw_spread, params.side_yaw_spread, count)
    tilt = rng.uniform(0.0, params.side_tilt, count)
    a = np.stack([np.cos(yaw) * np.cos(tilt), np.sin(yaw) * np.cos(tilt), -np.sin(tilt)], 1)  # approach axis
    y = np.stack([-np.sin(yaw), np.cos(yaw), np.zeros(count)], 1)  # finger axis, horizontal
    x = np.cross(y, a)
    T = np.zeros((count, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3], T[:, 3, 3] = x, y, a, p, 1.0
    return T


def _side_samples(
    checker: StaticCollisionChecker,
    scene: Scene,
    params: RoadmapParams,
    goal_q: np.ndarray,
    count: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, dict]:
    """Collision-free configurations for ``side_poses``: short IK from the nearest goal configuration
    (the pre-grasp is itself a side approach, so few iterations are needed); poses whose hand alone
    hits a static are dropped before IK."""
    from casco_robot.robot import IKOptions

    robot = checker.robot
    ik_opt = IKOptions(
        position_tol=2e-3, rotation_tol=2e-2, max_iterations=60, seeds=0, rng_seed=int(rng.integers(2**31))
    )
    goal_tcp = checker.kin.tcp_poses(goal_q)[:, :3, 3]
    out: list[np.ndarray] = []
    tried, screened = 0, 0
    max_tries = 6 * count
    while len(out) < count and tried < max_tries:
        batch = side_poses(scene, params, min(64, max_tries - tried), rng)
        tried += len(batch)
        for T in batch:
            if checker.hand_clearance(T) <= 0.0:
                screened += 1
                continue
            seed = goal_q[int(np.argmin(np.linalg.norm(goal_tcp - T[:3, 3], axis=1)))]
            for q in robot.ik_solutions(T, seeds=[seed], options=ik_opt, accept=robot.within_limits, max_solutions=1):
                if checker.is_free(q):
                    out.append(q)
                break
            if len(out) >= count:
                break
    return (np.array(out) if out else np.zeros((0, 7))), {
        "side": len(out),
        "side_tried": tried,
        "side_hand_hits": screened,
    }
