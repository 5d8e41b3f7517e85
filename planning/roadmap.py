"""The roadmap: a PRM in the Panda's 7-D joint space, statics hard, movable objects soft, with K diversified routes.

Construction (``build_roadmap``):
1. Goal configurations from ``planning.goals.resolve_goal`` (IK, collision-free); the start is
   ``scene.q_start``. Both must be free of statics and self-collision.
2. Nodes (reproducible from ``params.seed``), all collision-free:
   - ``focus_fraction`` of them have their TCP in the clutter region: the box around the movable
     objects (grown by ``focus_margin`` sideways, up to ``focus_height`` above the highest
     object top), i.e. above the table or inside the shelf, with the gripper pointing forward or
     down (TCP z axis no more than ``focus_up_max`` upwards). Drawn by rejection from batches of
     uniform samples through batched forward kinematics (no IK, so it is fast);
   - ``goal_fraction`` are Gaussian perturbations of the goal configurations (sigma ``goal_sigma``),
     so the final approach has alternatives;
   - the rest are uniform within the joint limits.
3. Edges: each node to its ``k_neighbors`` nearest nodes (scipy cKDTree, Euclidean joint-space
   metric scaled by ``joint_weights``), start and goals to ``k_terminal``; every straight edge
   is certified free by ``StaticCollisionChecker.edges_free`` (see planning.collision for the
   Cartesian bound between checks).
4. Routes: ``n_routes`` start-goal routes by repeated Dijkstra; after each route its edges'
   weights are multiplied by ``route_penalty`` so the next one prefers other edges; a route
   whose vertex sequence repeats an earlier one is not kept (penalty applied again and retried).

Cache (``load_or_build``): one ``.npz`` per key (no pickle; loaded with allow_pickle=False).
The key is a SHA-256 over the robot model (URDF and SRDF text), the statics, the robot base,
the start, the goal (with the target object's pose and shape for object goals) and the
parameters. The file stores its key and a SHA-256 digest of its arrays: a file whose key
differs (stale) or whose content does not match its digest / cannot be read (corrupted) is
rebuilt with a ``RoadmapCacheWarning``, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from casco_robot.errors import CascoError, IKError
from casco_robot.robot import Robot, default_robot, panda_srdf, panda_urdf
from casco_robot.robot_settings import PANDA, ArmLimits
from casco_robot.scene import Scene, Shape
from planning.collision import StaticCollisionChecker
from planning.goals import GoalConfigs, resolve_goal
from planning.roadmap_params import RoadmapError, RoadmapParams
from planning.routes import diversified_routes
from planning.sampling import clutter_region, sample_nodes, side_poses

# RoadmapParams and RoadmapError live in planning.roadmap_params, the node sampling in planning.sampling,
# the diversified routes in planning.routes; importable from here too.
__all__ = [
    "Roadmap",
    "RoadmapCacheError",
    "RoadmapCacheWarning",
    "RoadmapError",
    "RoadmapParams",
    "build_roadmap",
    "cache_path",
    "clutter_region",
    "diversified_routes",
    "load_or_build",
    "roadmap_key",
    "side_poses",
]

FORMAT_VERSION = 1
PARALLEL_MIN_EDGES = 2000  # below this, forking workers costs more than it saves


class RoadmapCacheError(CascoError):
    """A roadmap cache file is unreadable, corrupted or was built for another key."""


class RoadmapCacheWarning(UserWarning):
    """A cache file was stale or corrupted and has been rebuilt."""


@dataclass(eq=False)
class Roadmap:
    """A PRM: vertices ``configs`` (N,7); undirected edges as sorted adjacency arrays with joint-space lengths.

    ``neighbors[u]`` (sorted int array) and ``lengths[u]`` (float array, same order) list u's
    edges; a length is the joint-space distance under the roadmap's metric (``joint_weights``).
    ``start`` is the start vertex, ``goals`` the goal vertices, ``routes`` K start-goal vertex
    lists, ``key`` the cache key it was built for. ``vertex_ids`` maps vertices to the vertices
    of the roadmap this one was cut from (identity for a built roadmap).
    """

    configs: np.ndarray
    neighbors: list[np.ndarray]
    lengths: list[np.ndarray]
    start: int
    goals: np.ndarray
    routes: list[list[int]]
    params: RoadmapParams
    key: str
    vertex_ids: np.ndarray | None = None
    stats: dict = field(default_factory=dict)

    @property
    def hash(self) -> str:
        """The cache key (hash of robot model, statics, start, goal and parameters) this roadmap was built for."""
        return self.key

    @property
    def num_vertices(self) -> int:
        """Number of roadmap vertices."""
        return len(self.configs)

    @property
    def num_edges(self) -> int:
        """Number of undirected roadmap edges."""
        return int(sum(len(n) for n in self.neighbors) // 2)

    def edges(self) -> np.ndarray:
        """(E,2) undirected edges, u < v."""
        out = [np.stack([np.full(len(n), u), n], 1) for u, n in enumerate(self.neighbors) if len(n)]
        e = np.concatenate(out) if out else np.zeros((0, 2), int)
        return e[e[:, 0] < e[:, 1]]

    def edge_length(self, u: int, v: int) -> float:
        """Length of edge (u, v) in the roadmap's joint metric; KeyError if there is no such edge."""
        i = np.searchsorted(self.neighbors[u], v)
        if i >= len(self.neighbors[u]) or self.neighbors[u][i] != v:
            raise KeyError(f"no roadmap edge ({u}, {v})")
        return float(self.lengths[u][i])

    def has_edge(self, u: int, v: int) -> bool:
        """True if (u, v) is a roadmap edge."""
        n = self.neighbors[u]
        i = np.searchsorted(n, v)
        return bool(i < len(n) and n[i] == v)

    def is_goal(self, v: int) -> bool:
        """True if vertex v is one of the goal vertices."""
        return bool(np.any(self.goals == v))

    def path_length(self, path: list[int]) -> float:
        """Summed edge length of a vertex path."""
        return float(sum(self.edge_length(a, b) for a, b in zip(path[:-1], path[1:])))

    def subgraph(self, routes: list[list[int]] | None = None, induced: bool = False) -> Roadmap:
        """The roadmap restricted to the union of ``routes`` (default: its own routes).

        Keeps the routes' vertices and, by default, only the routes' edges; with ``induced`` every
        roadmap edge between kept vertices. Vertices are renumbered; ``vertex_ids`` gives the
        original numbers.
        """
        routes = self.routes if routes is None else routes
        if not routes:
            raise RoadmapError("subgraph needs at least one route")
        for r in routes:
            for a, b in zip(r[:-1], r[1:]):
                if not self.has_edge(a, b):
                    raise RoadmapError(f"route step ({a}, {b}) is not a roadmap edge")
        keep = np.unique(np.concatenate([np.asarray(r, int) for r in routes] + [[self.start], self.goals]))
        new = np.full(self.num_vertices, -1, int)
        new[keep] = np.arange(len(keep))
        if induced:
            allowed = None
        else:
            allowed = {(min(a, b), max(a, b)) for r in routes for a, b in zip(r[:-1], r[1:])}
        nbrs, lens = [], []
        for u in keep:
            n, l = self.neighbors[u], self.lengths[u]
            m = new[n] >= 0
            if allowed is not None:
                m &= np.array([(min(u, v), max(u, v)) in allowed for v in n], bool)
            order = np.argsort(new[n[m]])
            nbrs.append(new[n[m]][order])
            lens.append(l[m][order])
        base_ids = self.vertex_ids if self.vertex_ids is not None else np.arange(self.num_vertices)
        return Roadmap(
            configs=self.configs[keep],
            neighbors=nbrs,
            lengths=lens,
            start=int(new[self.start]),
            goals=new[self.goals],
            routes=[[int(new[v]) for v in r] for r in routes],
            params=self.params,
            key=self.key,
            vertex_ids=base_ids[keep],
            stats=dict(self.stats),
        )

    # ------------------------------------------------------------------ persistence

    def _arrays(self) -> dict[str, np.ndarray]:
        deg = np.array([len(n) for n in self.neighbors], np.int64)
        rl = np.array([len(r) for r in self.routes], np.int64)
        return {
            "format_version": np.array([FORMAT_VERSION], np.int64),
            "key": np.frombuffer(self.key.encode(), np.uint8),
            "params": np.frombuffer(json.dumps(self.params.to_json(), sort_keys=True).encode(), np.uint8),
            "configs": np.ascontiguousarray(self.configs, np.float64),
            "adj_ptr": np.concatenate([[0], np.cumsum(deg)]).astype(np.int64),
            "adj_idx": np.concatenate(self.neighbors).astype(np.int64) if self.neighbors else np.zeros(0, np.int64),
            "adj_len": np.concatenate(self.lengths).astype(np.float64) if self.lengths else np.zeros(0),
            "start": np.array([self.start], np.int64),
            "goals": np.asarray(self.goals, np.int64),
            "route_ptr": np.concatenate([[0], np.cumsum(rl)]).astype(np.int64),
            "route_idx": np.concatenate([np.asarray(r, np.int64) for r in self.routes])
            if self.routes
            else np.zeros(0, np.int64),
            "vertex_ids": np.asarray(
                self.vertex_ids if self.vertex_ids is not None else np.arange(self.num_vertices), np.int64
            ),
            "stats": np.frombuffer(json.dumps(self.stats, sort_keys=True, default=float).encode(), np.uint8),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the roadmap to ``path`` (.npz, no pickle) atomically, with a digest of its content."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = self._arrays()
        arrays["digest"] = np.frombuffer(_digest(arrays), np.uint8)
        from casco_robot.jsondoc import atomic_output

        with atomic_output(path) as tmp, open(tmp, "wb") as f:  # an interrupted save leaves no partial file
            np.savez(f, allow_pickle=False, **arrays)  # plain arrays only: the cache is never unpickled
        return path

    @staticmethod
    def load(path: str | os.PathLike, expected_key: str | None = None) -> Roadmap:
        """Read a roadmap; raises RoadmapCacheError when unreadable, corrupted or (with ``expected_key``) stale."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                a = {k: z[k] for k in z.files}
        except Exception as e:  # zip/CRC/format errors all mean: do not trust this file
            raise RoadmapCacheError(f"{path}: unreadable roadmap file ({type(e).__name__}: {e})") from e
        need = (
            "format_version",
            "key",
            "params",
            "configs",
            "adj_ptr",
            "adj_idx",
            "adj_len",
            "start",
            "goals",
            "route_ptr",
            "route_idx",
            "vertex_ids",
            "stats",
            "digest",
        )
        missing = [k for k in need if k not in a]
        if missing:
            raise RoadmapCacheError(f"{path}: missing arrays {missing}")
        if int(a["format_version"][0]) != FORMAT_VERSION:
            raise RoadmapCacheError(f"{path}: format version {int(a['format_version'][0])}, expected {FORMAT_VERSION}")
        digest = a.pop("digest")
        if bytes(digest) != _digest(a):
            raise RoadmapCacheError(f"{path}: content does not match its digest (corrupted)")
        key = bytes(a["key"]).decode()
        if expected_key is not None and key != expected_key:
            raise RoadmapCacheError(f"{path}: built for key {key[:16]}..., expected {expected_key[:16]}... (stale)")
        try:
            params = RoadmapParams.from_json(json.loads(bytes(a["params"]).decode()))
            ptr, idx, ln = a["adj_ptr"], a["adj_idx"], a["adj_len"]
            n = len(a["configs"])
            if len(ptr) != n + 1 or ptr[-1] != len(idx) or len(ln) != len(idx):
                raise ValueError("adjacency arrays are inconsistent")
            rp, ri = a["route_ptr"], a["route_idx"]
            return Roadmap(
                configs=a["configs"],
                neighbors=np.split(idx, ptr[1:-1]),
                lengths=np.split(ln, ptr[1:-1]),
                start=int(a["start"][0]),
                goals=a["goals"],
                routes=[ri[rp[i] : rp[i + 1]].tolist() for i in range(len(rp) - 1)],
                params=params,
                key=key,
                vertex_ids=a["vertex_ids"],
                stats=json.loads(bytes(a["stats"]).decode()),
            )
        except Exception as e:
            raise RoadmapCacheError(f"{path}: invalid roadmap content ({type(e).__name__}: {e})") from e


def _digest(arrays: dict[str, np.ndarray]) -> bytes:
    h = hashlib.sha256()
    for k in sorted(arrays):
        v = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(v.dtype).encode())
        h.update(str(v.shape).encode())
        h.update(v.tobytes())
    return h.digest()


# ---------------------------------------------------------------------- key


def _shape_json(s: Shape) -> dict[str, Any]:
    """A shape's kind, size, pose and (meshes) content digest, for the cache key."""
    d: dict[str, Any] = {"kind": s.kind, "size": list(s.size), "pose": [list(s.pose.position), list(s.pose.quaternion)]}
    if s.kind == "mesh":
        d["mesh"] = hashlib.sha256(
            np.ascontiguousarray(s.vertices, np.float64).tobytes() + np.ascontiguousarray(s.faces, np.int64).tobytes()
        ).hexdigest()
    return d


def _result_params(params: RoadmapParams) -> dict:
    """The parameters that can change the roadmap (process count and batch size cannot)."""
    d = params.to_json()
    d.pop("workers")
    d["collision"].pop("chunk")
    return d


def roadmap_key(scene: Scene, params: RoadmapParams, arm: ArmLimits = PANDA) -> str:
    """SHA-256 cache key over robot model (its URDF and, for another arm than the Panda, that arm's
    joint ranges), statics, robot base, start, goal and parameters."""
    g = scene.goal
    goal: dict[str, Any] = {"kind": g.kind, "q": g.q, "standoff": g.standoff, "target": g.target}
    if g.pose is not None:
        goal["pose"] = [list(g.pose.position), list(g.pose.quaternion)]
    if g.kind == "object" and g.target in scene.object_names:
        obj = scene.objects[scene.object_index(g.target)]
        goal["target_pose"] = [list(obj.pose.position), list(obj.pose.quaternion)]
        goal["target_shapes"] = [_shape_json(s) for s in obj.shapes]
    doc = {
        "format": FORMAT_VERSION,
        "urdf": hashlib.sha256(panda_urdf(False).encode()).hexdigest(),
        "srdf": hashlib.sha256(panda_srdf().encode()).hexdigest(),
        "statics": [
            {
                "name": s.name,
                "pose": [list(s.pose.position), list(s.pose.quaternion)],
                "shapes": [_shape_json(x) for x in s.shapes],
            }
            for s in scene.statics
        ],
        "robot_base": [list(scene.robot_base.position), list(scene.robot_base.quaternion)],
        "q_start": list(scene.q_start),
        "goal": goal,
        "params": _result_params(params),
    }
    if arm != PANDA:  # the Panda's keys stay those of the roadmaps cached before arms were told apart
        doc["arm"] = [arm.name, list(arm.q_min), list(arm.q_max)]
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=float).encode()).hexdigest()


# ---------------------------------------------------------------------- construction


_WORKER_CHECKER: StaticCollisionChecker | None = None  # inherited by forked edge-checking workers


def _quiet_worker() -> None:
    """Set up a forked edge-checking worker: interrupts are the driver's (it inherited the driver's
    handlers, which would raise KeyboardInterrupt here too: Ctrl-C goes to the whole process group,
    and the pool ends its workers with SIGTERM); a write to a pipe whose reader is gone ends it
    silently instead of a BrokenPipeError traceback; and it ends, silently, as soon as the driver is
    gone (the other workers hold the pool's pipes open, so it would otherwise wait for work forever)."""
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    threading.Thread(target=_exit_with_driver, args=(parent,), daemon=True).start()


def _exit_with_driver(parent: int) -> None:
    """Any POSIX: end this worker once its driver ``parent`` is gone."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _check_edges_worker(args: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, int]:
    """In a forked worker: (free flag per edge QA[e] -> QB[e], checks run) with the inherited checker."""
    QA, QB = args
    c = _WORKER_CHECKER
    if c is None:
        raise RoadmapError("edge-checking worker without a checker (it must be forked by _check_candidates)")
    before = c.checks
    ok = c.edges_free(QA, QB)
    return ok, c.checks - before


def _approach_configs(
    robot: Robot, checker: StaticCollisionChecker, goal: GoalConfigs, distance: float, steps: int, scene_name: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(goals, approaches, chain, n_inner): per goal configuration a chain of up to ``steps`` approach
    configurations with the TCP evenly spaced back to ``distance`` along the goal's approach axis
    (same orientation), each collision-free and joined to the previous one by a free straight edge.
    A chain stops where the next step is infeasible (a static in the way, no IK): the goal keeps the
    steps it has; goals without even one are dropped (a joint-space goal has no approach axis: kept
    as is). ``approaches`` lists the ``n_inner`` inner vertices first, then one outermost vertex per
    goal; ``chain`` (P,2) holds the chain edges numbered as [start, goals..., approaches...]."""
    if goal.tcp_poses is None:
        return goal.configs, np.zeros((0, 7)), np.zeros((0, 2), int), 0
    kept: list[np.ndarray] = []
    chains: list[list[np.ndarray]] = []
    for q, T in zip(goal.configs, goal.tcp_poses):
        chain: list[np.ndarray] = []
        prev = q
        for k in range(1, steps + 1):
            Tp = np.array(T, dtype=float)
            Tp[:3, 3] -= distance * k / steps * Tp[:3, 2]  # the TCP z axis is the approach direction
            try:
                qp = robot.ik(Tp, seeds=[prev])
            except IKError:
                break
            if not (checker.is_free(qp) and checker.edges_free(qp[None], prev[None])[0]):
                break
            chain.append(qp)
            prev = qp
        if chain:
            kept.append(q)
            chains.append(chain)
    if not chains:
        raise RoadmapError(
            f"scene '{scene_name}': no collision-free approach configuration {distance / steps:.3f} m back from any goal configuration"
        )
    m = len(kept)
    n_inner = sum(len(c) - 1 for c in chains)
    inner: list[np.ndarray] = []
    outer: list[np.ndarray] = []
    pairs: list[tuple[int, int]] = []
    for g, c in enumerate(chains):
        ids = [1 + g] + [1 + m + len(inner) + k for k in range(len(c) - 1)] + [1 + m + n_inner + g]
        pairs += list(zip(ids[:-1], ids[1:]))
        inner += c[:-1]
        outer.append(c[-1])
    return np.array(kept), np.array(inner + outer), np.array(pairs, int), n_inner


def _candidate_edges(X: np.ndarray, params: RoadmapParams, n_terminals: int) -> np.ndarray:
    """(E,2) unique candidate pairs u < v: k nearest neighbours (terminals: k_terminal), in the metric's coordinates."""
    from scipy.spatial import cKDTree

    tree = cKDTree(X)
    k = min(params.k_neighbors + 1, len(X))
    _, nn = tree.query(X, k=k)
    pairs = [np.stack([np.repeat(np.arange(len(X)), k - 1), nn[:, 1:].ravel()], 1)]
    kt = min(params.k_terminal + 1, len(X))
    if n_terminals:
        _, nt = tree.query(X[:n_terminals], k=kt)
        pairs.append(np.stack([np.repeat(np.arange(n_terminals), kt - 1), nt[:, 1:].ravel()], 1))
    e = np.sort(np.concatenate(pairs), axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def build_roadmap(
    scene: Scene, params: RoadmapParams | None = None, progress: bool = True, robot: Robot | None = None
) -> Roadmap:
    """Build the PRM of ``scene`` (see the module docstring). Raises RoadmapError / GoalError when impossible.

    Four steps, each timed in ``Roadmap.stats``: the goal configurations (and their approach chains),
    the node samples, the collision-checked k-NN edges, the diversified routes."""
    from tqdm import tqdm

    params = params or RoadmapParams()
    params.validate()
    t0 = time.perf_counter()
    robot = robot or default_robot()
    checker = StaticCollisionChecker(scene, robot, params.collision)
    bar = tqdm(total=4, desc=f"roadmap {scene.name}", disable=not progress, leave=False)
    timings = {}

    bar.set_postfix_str("goal IK")
    q_start, goal_q, approach_q, chain, n_inner_approach = _terminal_configs(scene, robot, checker, params)
    timings["goals"] = time.perf_counter() - t0
    bar.update()

    bar.set_postfix_str("sampling")
    t = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    samples, sample_stats = sample_nodes(checker, scene, params, goal_q, rng)
    configs = np.concatenate([q_start[None], goal_q, approach_q, samples])
    n_term = 1 + len(goal_q)
    timings["sampling"] = time.perf_counter() - t
    bar.update()

    bar.set_postfix_str("edges")
    t = time.perf_counter()
    w = np.ones(7) if params.joint_weights is None else np.asarray(params.joint_weights, float)
    X = configs * w
    cand = _knn_candidates(X, params, n_term, len(approach_q), n_inner_approach, chain)
    ok, edge_checks = _check_candidates(checker, configs, cand, params, progress)
    edges = cand[ok]
    lengths = np.linalg.norm(X[edges[:, 1]] - X[edges[:, 0]], axis=1)
    timings["edges"] = time.perf_counter() - t
    bar.update()

    bar.set_postfix_str("routes")
    t = time.perf_counter()
    n = len(configs)
    goals = np.arange(1, n_term)
    routes = _routes(scene, checker, configs, edges, lengths, goals, params)
    timings["routes"] = time.perf_counter() - t
    bar.update()
    bar.close()

    neighbors, neighbor_lengths = _adjacency(n, edges, lengths)
    stats = {
        "candidate_edges": int(len(cand)),
        "edges": int(len(edges)),
        "edge_checks": edge_checks,
        **{f"nodes_{k}": v for k, v in sample_stats.items()},
        **{f"time_{k}": v for k, v in timings.items()},
        "time_total": time.perf_counter() - t0,
    }
    return Roadmap(
        configs=configs,
        neighbors=neighbors,
        lengths=neighbor_lengths,
        start=0,
        goals=goals,
        routes=routes,
        params=params,
        key=roadmap_key(scene, params, robot.arm),
        vertex_ids=np.arange(n),
        stats=stats,
    )


def _terminal_configs(
    scene: Scene, robot: Robot, checker: StaticCollisionChecker, params: RoadmapParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The roadmap's terminals: (q_start, goal configurations, approach vertices, approach chain edges,
    number of inner approach vertices). The start must be free; the goals come from ``resolve_goal``
    and, with ``approach_distance`` > 0, each gets its chain of approach vertices."""
    q_start = np.asarray(scene.q_start, dtype=float)
    if not checker.is_free(q_start):
        raise RoadmapError(
            f"start configuration {np.round(q_start, 4).tolist()} of scene '{scene.name}' collides with a static obstacle or itself (or is outside the joint limits)"
        )
    goal = resolve_goal(scene, robot, checker, params.goals)
    goal_q = goal.configs
    approach_q, chain, n_inner_approach = np.zeros((0, 7)), np.zeros((0, 2), int), 0
    if params.approach_distance > 0:
        goal_q, approach_q, chain, n_inner_approach = _approach_configs(
            robot, checker, goal, params.approach_distance, params.approach_steps, scene.name
        )
    return q_start, goal_q, approach_q, chain, n_inner_approach


def _knn_candidates(
    X: np.ndarray, params: RoadmapParams, n_term: int, n_approach: int, n_inner_approach: int, chain: np.ndarray
) -> np.ndarray:
    """The candidate edges (sorted vertex pairs) among the weighted configurations ``X`` (start, the
    ``n_term`` - 1 goals, the ``n_approach`` approach vertices, the samples): k-NN edges, where start,
    goals and approach vertices get ``k_terminal`` neighbours. With approach vertices a goal is entered
    only through its chain, along the approach axis: goals and the ``n_inner_approach`` inner approach
    vertices keep only their ``chain`` edges, the outermost joins the k-NN graph."""
    cand = _candidate_edges(X, params, n_term + n_approach)
    if n_approach:
        n_inner = n_term + n_inner_approach  # inner approach vertices: n_term .. n_inner-1
        chained = (cand >= 1) & (cand < n_inner)
        cand = cand[~chained.any(axis=1)]
        cand = np.unique(np.concatenate([np.sort(chain, axis=1), cand]), axis=0)
    return cand


def _check_candidates(
    checker: StaticCollisionChecker, configs: np.ndarray, cand: np.ndarray, params: RoadmapParams, progress: bool
) -> tuple[np.ndarray, int]:
    """(free flag per candidate edge, edge checks run): in ``params.workers`` forked processes sharing the
    checker when there are enough candidates, else in this process."""
    import multiprocessing as mp

    from tqdm import tqdm

    checks_before = checker.checks
    parallel = params.workers > 1 and len(cand) >= PARALLEL_MIN_EDGES and "fork" in mp.get_all_start_methods()
    if parallel:
        global _WORKER_CHECKER
        _WORKER_CHECKER = checker
        parts = np.array_split(np.random.default_rng(0).permutation(len(cand)), params.workers)  # balanced halves
        try:
            with mp.get_context("fork").Pool(params.workers, initializer=_quiet_worker) as pool:
                res = pool.map(_check_edges_worker, [(configs[cand[p, 0]], configs[cand[p, 1]]) for p in parts])
        finally:
            _WORKER_CHECKER = None
        ok = np.zeros(len(cand), bool)
        for p, (o, _) in zip(parts, res):
            ok[p] = o
        return ok, int(sum(n for _, n in res))
    edge_bar = tqdm(total=len(cand), desc="edges", unit="edge", disable=not progress, leave=False)
    ok = checker.edges_free(configs[cand[:, 0]], configs[cand[:, 1]], on_progress=edge_bar.update)
    edge_bar.close()
    return ok, checker.checks - checks_before


def _routes(
    scene: Scene,
    checker: StaticCollisionChecker,
    configs: np.ndarray,
    edges: np.ndarray,
    lengths: np.ndarray,
    goals: np.ndarray,
    params: RoadmapParams,
) -> list[list[int]]:
    """The K diversified start-goal routes (``diversified_routes`` from vertex 0); RoadmapError when the
    start reaches no goal, a warning when fewer than K distinct routes exist."""
    n = len(configs)
    tcp = checker.kin.tcp_poses(configs)[:, :3, 3] if params.corridor_penalty > 1.0 else None
    routes = diversified_routes(
        n,
        edges,
        lengths,
        0,
        goals,
        params.n_routes,
        params.route_penalty,
        params.max_route_attempts,
        tcp=tcp,
        corridor_penalty=params.corridor_penalty,
        corridor_radius=params.corridor_radius,
    )
    if not routes:
        raise RoadmapError(
            f"scene '{scene.name}': the start is not connected to any goal configuration in a roadmap of {n} vertices and {len(edges)} edges; raise n_nodes or k_neighbors"
        )
    if len(routes) < params.n_routes:
        warnings.warn(
            f"scene '{scene.name}': only {len(routes)} distinct routes of {params.n_routes} requested",
            RuntimeWarning,
            stacklevel=3,
        )
    return routes


def _adjacency(n: int, edges: np.ndarray, lengths: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per vertex its neighbours in increasing order and the edge lengths to them (both directions of
    every undirected edge)."""
    order = np.lexsort((np.r_[edges[:, 1], edges[:, 0]], np.r_[edges[:, 0], edges[:, 1]]))
    src = np.r_[edges[:, 0], edges[:, 1]][order]
    dst = np.r_[edges[:, 1], edges[:, 0]][order]
    ln = np.r_[lengths, lengths][order]
    ptr = np.searchsorted(src, np.arange(n + 1))
    return np.split(dst, ptr[1:-1]), np.split(ln, ptr[1:-1])


def cache_path(cache_dir: str | os.PathLike, key: str) -> Path:
    """File of the cached roadmap with key ``key`` in ``cache_dir``."""
    return Path(cache_dir) / f"roadmap-{key[:24]}.npz"


def load_or_build(
    scene: Scene,
    params: RoadmapParams | None = None,
    cache_dir: str | os.PathLike = ".casco-cache",
    progress: bool = True,
    robot: Robot | None = None,
) -> Roadmap:
    """The cached roadmap for (robot, statics, start, goal, params), built and saved when missing, stale or corrupted."""
    params = params or RoadmapParams()
    robot = robot or default_robot()
    key = roadmap_key(scene, params, robot.arm)
    path = cache_path(cache_dir, key)
    if path.exists():
        try:
            return Roadmap.load(path, expected_key=key)
        except RoadmapCacheError as e:
            warnings.warn(f"rebuilding roadmap: {e}", RoadmapCacheWarning, stacklevel=2)
    rm = build_roadmap(scene, params, progress=progress, robot=robot)
    from casco_robot.errors import OutputError

    try:
        rm.save(path)
    except (OutputError, OSError) as e:  # a full disk or a folder gone read-only: the roadmap is still good
        why = str(e) if isinstance(e, OutputError) else f"cannot write {path}: {e.strerror or e}"
        warnings.warn(f"{why}; planning goes on without caching the roadmap", RoadmapCacheWarning, stacklevel=2)
    return rm
