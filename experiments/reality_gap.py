"""``casco-robot bench gap``: plans made on the perceived scene, executed in seeded true worlds.

The replay evaluation (:mod:`experiments.replay`) judges a path in the planner's own physics. Here
the plan meets a world it did not model (issue #33):

1. **Belief.** The generator's scene (``casco_robot.instances.benchmark_instance``) is rendered by
   the simulated camera (seeded by the instance, the arm at its start in view) and built into a
   scene by perception (:func:`perception.build_scene`), risk levels from the label table, the
   target chosen as the perceived object within 5 cm of the true target's centre (the demo's
   click). Masses come from perception's density priors, shapes and poses from the depth image;
   objects the camera does not see are not in the belief. Tabletop: the camera and support
   detection of the demo. Shelf: a camera in front of the shelf looking in under the third board
   (``SHELF_CAMERA``), the segmentation cropped to the shelf's inside (so walls and boards are no
   objects) and the known shelf model as the statics (a shelf's walls are no support plane). A
   belief that cannot be built is recorded as a perception failure of every method and world.
2. **Plan.** Every method plans on the belief (:func:`planning.baselines.run_method`, the runner's
   search options), each search method on a fresh transition model.
3. **True worlds.** World k of an instance is the generator's scene under a :class:`ModelError`
   drawn from ``numpy.random.default_rng((instance, k))``: per object, in scene order, a mass
   factor, a sliding friction factor (torsional resistance, mu * a * 2/3 in the world builder,
   follows it) and a rolling resistance factor, each log-uniform in [1/1.5, 1.5], then a planar
   offset (two normal draws, std 3 mm) and a yaw (normal, std 0.03 rad). The rescaled objects'
   own friction rules their contacts (``execution.sim_backend``'s geom priority). A world is
   accepted when it rests: simulated 1 s with the arm holding, no object moves more than 5 mm
   (the instance table's criterion; a nudge that makes objects interpenetrate fails it). Otherwise
   the next draw of the same generator is taken, up to ``ModelError.max_redraws`` times; the
   record says how many were redrawn.
4. **Execution.** *Open loop*: the planned path on the simulated backend of the true world, no
   observation, no replanning, a backend fault (the arm held more than 0.2 rad off its path) ends
   the run. *Closed loop*: the executor as the demo runs it: after each edge the simulated camera
   renders the true world (arm included) and perception's tracker observes it; a discrepancy
   replans with the method's own planner (:class:`execution.replanning.PlannerReplanner` with the
   method's search options; the static baselines replan their MCR from the current vertex on
   labels at the observed arrangement with paid objects free, and predict with the belief's
   rollouts), a fault is recovered and the edge blocked.
5. **Outcome in the true world.** After every trajectory the true world's objects are compared with
   their start: an object out of the displacement tolerance (1 cm, 10 degrees) is displaced; the
   realized risk is the pay-once risk of those objects at the true levels. The *planned* risk is
   what the method's model predicts for its plan: the pay-once risk of the predicted A|B sets
   (a static baseline's path rolled out in the belief's physics), at the perceived levels.

Records: JSON lines in ``OUT/gap.jsonl``, key (family, instance, world, method, loop, config),
written by the driver alone (``experiments.runner.ResultsWriter``), so a rerun skips what is done.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.geometry import quat_multiply, yaw_quat
from casco_robot.objectsets import bits, pay_once_risk
from casco_robot.scene import Arrangement, Pose, Scene
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from execution.sim_backend import Perturbation, SimulatedBackend

GAP_METHODS = ("casco_dijkstra", "direct_only_dynamic", "uniform_mcr", "weighted_static_mcr")
STATIC_METHODS = ("uniform_mcr", "weighted_static_mcr")
LOOPS = ("open", "closed")
REFERENCE = "casco_dijkstra"  # CaSCo with the planner's defaults
RESULTS_FILE = "gap.jsonl"
TARGET_RADIUS = 0.05  # m: the perceived target is the object whose centre is this close to the true one's
REST_SECONDS = 1.0  # the instance table's rest check (experiments.instances)
REST_TOLERANCE_M = 0.005
DISPLACED_POSITION = 0.01  # m, the planner's displacement tolerance
DISPLACED_ROTATION = math.radians(10.0)
LEVELS = 5
# The shelf family seen from the front: beside the robot, under the third board, looking at the second.
SHELF_CAMERA_EYE = (0.05, -0.38, 0.66)
SHELF_CAMERA_TARGET = (0.62, 0.0, 0.40)
SHELF_CROP = ((0.45, -0.395, 0.36), (0.765, 0.395, 0.73))  # the inside of the shelf above its second board
SECTION_BEGIN = "<!-- reality-gap: written by casco-robot bench gap --report from the records -->"
SECTION_END = "<!-- reality-gap: end -->"


class PerceptionFailure(CascoError):
    """The belief of an instance could not be built (no support, no target, an error of perception)."""


# ----------------------------------------------------------------------------- model error


@dataclass(frozen=True)
class ModelError:
    """How a true world differs from the generator's scene (see the module docstring, step 3).

    Ranges are (low, high) of log-uniform factors; ``(1, 1)`` leaves the value as it is. Standard
    deviations in m and rad."""

    mass: tuple[float, float] = (1 / 1.5, 1.5)
    friction: tuple[float, float] = (1 / 1.5, 1.5)
    rolling: tuple[float, float] = (1 / 1.5, 1.5)
    position_std: float = 0.003
    yaw_std: float = 0.03
    max_redraws: int = 20

    @classmethod
    def zero(cls) -> ModelError:
        """No error: the true world is the scene itself, physics and all."""
        return cls((1.0, 1.0), (1.0, 1.0), (1.0, 1.0), 0.0, 0.0)

    @property
    def is_zero(self) -> bool:
        return (
            all(r == (1.0, 1.0) for r in (self.mass, self.friction, self.rolling))
            and self.position_std == 0
            and self.yaw_std == 0
        )

    @property
    def name(self) -> str:
        """The error's part of a record's configuration name."""
        return f"m{self.mass[1]:g}-f{self.friction[1]:g}-r{self.rolling[1]:g}-p{self.position_std * 1e3:g}mm-y{self.yaw_std:g}"


@dataclass
class TrueWorld:
    """One drawn true world: the scene (masses, frictions, poses changed), the factors per object and
    how many draws were rejected for not resting."""

    scene: Scene
    mass: np.ndarray
    friction: np.ndarray
    rolling: np.ndarray
    shift: np.ndarray  # (n, 2) m
    yaw: np.ndarray  # (n,) rad
    redraws: int = 0
    rest_motion_m: float = 0.0
    error: ModelError = field(default_factory=ModelError)

    def backend(self, observer: Any = None) -> SimulatedBackend:
        """A fresh simulated backend of this world (the executor's robot)."""
        scene = self.scene
        if self.error.is_zero:
            return SimulatedBackend(scene, observer=observer)
        # scene already holds the scaled masses and frictions; the explicit unit scales only make each
        # object's own friction rule its contacts (geom priority), as a friction-perturbed backend does
        ones = {o.name: 1.0 for o in scene.objects}
        backend = SimulatedBackend(scene, perturbation=Perturbation(friction_scale=ones), observer=observer)
        model, world = backend.world.model, backend.world
        for i in range(len(scene.objects)):
            geoms = world.geom_object == i
            model.geom_friction[geoms, 1] *= self.friction[i]  # torsional: mu * a * 2/3
            model.geom_friction[geoms, 2] *= self.rolling[i]
        return backend


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float], n: int) -> np.ndarray:
    lo, hi = bounds
    return np.exp(rng.uniform(math.log(lo), math.log(hi), n)) if hi > lo else np.full(n, float(lo))


def _nudged(scene: Scene, mass: np.ndarray, friction: np.ndarray, shift: np.ndarray, yaw: np.ndarray) -> Scene:
    objects = []
    for i, o in enumerate(scene.objects):
        pos = np.asarray(o.pose.position, dtype=float) + np.array([shift[i, 0], shift[i, 1], 0.0])
        quat = quat_multiply(yaw_quat(float(yaw[i])), np.asarray(o.pose.quaternion, dtype=float))
        pose = Pose.of(pos, quat) if (shift[i].any() or yaw[i]) else o.pose
        objects.append(replace(o, mass=float(o.mass * mass[i]), friction=float(o.friction * friction[i]), pose=pose))
    return replace(scene, objects=objects)


def rest_motion(backend: SimulatedBackend, seconds: float = REST_SECONDS) -> float:
    """Largest object displacement (m) of the backend's world over ``seconds`` with the arm holding its start."""
    import mujoco

    world = backend.world
    data = world.make_data()
    x0 = world.object_positions(data).copy()
    for _ in range(int(round(seconds / world.model.opt.timestep))):
        mujoco.mj_step(world.model, data)
    moved = np.linalg.norm(world.object_positions(data) - x0, axis=1)
    return float(moved.max(initial=0.0))


def draw_world(scene: Scene, error: ModelError, instance: int, world: int) -> TrueWorld:
    """True world ``world`` of ``instance``: ``scene`` under ``error``, redrawn until it rests."""
    n = len(scene.objects)
    if error.is_zero:
        z = np.zeros(n)
        return TrueWorld(scene, z + 1, z + 1, z + 1, np.zeros((n, 2)), z, 0, 0.0, error)
    rng = np.random.default_rng((int(instance), int(world)))
    motion = math.inf
    for attempt in range(error.max_redraws + 1):
        mass = _log_uniform(rng, error.mass, n)
        friction = _log_uniform(rng, error.friction, n)
        rolling = _log_uniform(rng, error.rolling, n)
        shift = rng.normal(0.0, 1.0, (n, 2)) * error.position_std
        yaw = rng.normal(0.0, 1.0, n) * error.yaw_std
        tw = TrueWorld(_nudged(scene, mass, friction, shift, yaw), mass, friction, rolling, shift, yaw, attempt)
        tw.error = error
        motion = rest_motion(tw.backend())
        tw.rest_motion_m = motion
        if motion <= REST_TOLERANCE_M:
            return tw
    raise CascoError(
        f"{scene.name}: no true world of instance {instance}, world {world} rests within "
        f"{error.max_redraws + 1} draws (last moved {motion * 1e3:.1f} mm in {REST_SECONDS:g} s)"
    )


# ----------------------------------------------------------------------------- belief


@dataclass
class Belief:
    """The perceived scene (levels applied, goal at the perceived target), its risks, which true object
    each perceived one is (-1: none; the simulated camera's instance ids), and what perception made."""

    scene: Scene
    risks: np.ndarray
    truth_index: list[int]
    built: Any  # perception.scene_builder.SceneBuildResult
    segmentation: Any  # perception.segmentation.SegmentationOptions
    camera_pose: np.ndarray
    seconds: float


def camera_pose(family: str) -> np.ndarray:
    """T_base_camera of the family's simulated camera."""
    from perception.simcamera import SimulatedCamera, look_at

    if family == "shelf":
        return look_at(SHELF_CAMERA_EYE, SHELF_CAMERA_TARGET)
    return np.asarray(SimulatedCamera().T_base_camera)


def perceive(truth: Scene, family: str, seed: int) -> Belief:
    """The belief of ``truth`` (module docstring, step 1); PerceptionFailure when it cannot be built."""
    from casco_robot.scenarios import shelf_statics
    from casco_robot.scene import Goal
    from perception.scene_builder import SceneBuildOptions, build_scene
    from perception.segmentation import SegmentationOptions
    from perception.simcamera import SimulatedCamera
    from risk.estimators import LabelTableEstimator
    from risk.report import apply_report, risks_vector

    t0 = time.perf_counter()
    pose = camera_pose(family)
    seg = SegmentationOptions()
    opts = SceneBuildOptions(
        q_start=truth.q_start, robot_base=truth.robot_base, workspace=truth.workspace, progress=False
    )
    if family == "shelf":
        seg = replace(seg, crop_lower=SHELF_CROP[0], crop_upper=SHELF_CROP[1])
        opts = replace(opts, statics=shelf_statics())
    opts = replace(opts, segmentation=seg)
    try:
        frame = SimulatedCamera(T_base_camera=pose, seed=int(seed)).render(truth, arm_q=np.asarray(truth.q_start))
        built = build_scene([frame], opts)
    except CascoError as e:
        raise PerceptionFailure(f"{type(e).__name__}: {e}") from e
    scene = built.scene
    if not scene.objects:
        raise PerceptionFailure("perception found no objects")
    goal = truth.goal
    target = (
        truth.objects[truth.object_index(goal.target)]
        if goal is not None and goal.kind == "object" and goal.target is not None
        else None
    )
    if target is None:
        raise PerceptionFailure("the true scene has no object goal")
    p = np.asarray(target.pose.position, dtype=float)
    dist = [float(np.linalg.norm(np.asarray(o.pose.position) - p)) for o in scene.objects]
    k = int(np.argmin(dist))
    if dist[k] > TARGET_RADIUS:
        raise PerceptionFailure(
            f"the target {target.name} was not perceived (nearest perceived centre {dist[k] * 100:.1f} cm away)"
        )
    standoff = goal.standoff
    scene = replace(
        scene, goal=Goal.at_object(scene.objects[k].name, standoff=standoff), name=f"{truth.name}-perceived"
    )
    scene = apply_report(scene, LabelTableEstimator().assess(scene))
    truth_index = [int(s.instance) if s.instance is not None else -1 for s in built.segments]
    return Belief(scene, risks_vector(scene), truth_index, built, seg, pose, time.perf_counter() - t0)


def identity_belief(scene: Scene, family: str = "tabletop") -> Belief:
    """A belief that is ``scene`` itself (every object mapped to itself): for executing a plan in its own
    physics. It has no perception result, so it is for the open loop only."""
    from risk.report import risks_vector

    return Belief(scene, risks_vector(scene), list(range(len(scene.objects))), None, None, camera_pose(family), 0.0)


# ----------------------------------------------------------------------------- plans


@dataclass
class MethodPlan:
    """A method's plan on the belief: the executor's Plan (None: no path), what the method optimized, the
    risk its model predicts (pay-once over the predicted A|B at the perceived levels) and that set."""

    method: str
    status: str
    plan: Plan | None
    planned_cost: float | None
    planned_risk: float | None
    planned_set: int
    planning_time_s: float
    rollouts: int
    belief_failure: str | None = None  # a static path the belief's own physics does not complete


def _search_options(budget_s: float) -> Any:
    from planning.planner import planner_search_options

    return planner_search_options(time_budget_s=budget_s, batch_size=1)  # the runner's


def _predict(
    planner: Any, path: list[int], start: Arrangement
) -> tuple[list[Arrangement], list[int], list[int], str | None]:
    """A path rolled out in the belief's physics: arrangements and A/B per edge; after a failed edge
    the arrangement is held and nothing is predicted displaced."""
    x, xs, direct, cascade, failure = start, [], [], [], None
    for u, v in zip(path[:-1], path[1:]):
        if failure is None:
            t = planner.model.simulate(x, (int(u), int(v)))
            if t.ok:
                x = t.arrangement
                xs.append(x)
                direct.append(int(t.direct))
                cascade.append(int(t.cascade) & ~int(t.direct))
                continue
            failure = str(t.failure)
        xs.append(x)
        direct.append(0)
        cascade.append(0)
    return xs, direct, cascade, failure


def plan_method(planner: Any, method: str, budget_s: float, labels: Any = None) -> MethodPlan:
    """Plan with ``method`` on the planner's belief (module docstring, step 2)."""
    from planning.baselines import SEARCH_METHODS, run_method

    if method in SEARCH_METHODS:
        planner.fresh_model()
    res = run_method(planner, method, _search_options(budget_s), labels)
    cost = float(res.planned_cost) if np.isfinite(res.planned_cost) else None
    if not res.path:
        return MethodPlan(method, res.status, None, cost, None, 0, res.planning_time_s, int(res.rollouts))
    configs = planner.roadmap.configs
    failure = None
    if res.search is not None:
        s = res.search
        xs, direct, cascade = list(s.arrangements), [int(a) for a in s.direct], [int(b) for b in s.cascade]
    else:
        xs, direct, cascade, failure = _predict(planner, list(res.path), planner.scene.arrangement())
    planned = 0
    for a, b in zip(direct, cascade):
        planned |= a | b
    plan = Plan(list(res.path), configs, xs, direct, cascade, cost if cost is not None else math.nan)
    return MethodPlan(
        method,
        res.status,
        plan,
        cost,
        pay_once_risk(planned, [float(r) for r in planner.risks]),
        planned,
        res.planning_time_s,
        int(res.rollouts),
        failure,
    )


class StaticReplanner:
    """The executor's replan callable for a static baseline: its MCR from the current vertex on labels at
    the observed arrangement, objects already paid (and vanished ones, which are paid) at weight 0,
    blocked edges left out; the new path's predictions are the belief's rollouts from there."""

    def __init__(self, planner: Any, method: str):
        self.planner = planner
        self.method = method
        self.calls = 0

    def __call__(
        self, vertex: int, observed: Arrangement, paid: int, absent: int = 0, blocked: Sequence[tuple[int, int]] = ()
    ) -> Plan | None:
        from planning.baselines import StaticLabels
        from planning.static_mcr import solve_mcr

        self.calls += 1
        p = self.planner
        labels = StaticLabels(p, observed)
        weights = np.ones(len(p.risks)) if self.method == "uniform_mcr" else np.asarray(p.risks, dtype=float).copy()
        for i in bits(paid | absent):
            weights[i] = 0.0
        stop = {(int(u), int(v)) for u, v in blocked}
        res = solve_mcr(
            p.graph.neighbors,
            labels,
            weights,
            int(vertex),
            [int(g) for g in p.roadmap.goals],
            p.roadmap.edge_length,
            blocked=(lambda u, v: (u, v) in stop) if stop else None,
        )
        if not res.path:
            return None
        xs, direct, cascade, _ = _predict(p, list(res.path), observed)
        return Plan(list(res.path), p.roadmap.configs, xs, direct, cascade, float(res.cost))


# ----------------------------------------------------------------------------- execution


class GroundTruthBackend:
    """The executor's backend: a simulated backend of the true world whose objects are checked against
    their start after every trajectory (``displaced``, true object indices)."""

    def __init__(self, backend: SimulatedBackend):
        self.inner = backend
        self.start = backend.world.get_arrangement(backend.data)
        self.displaced = 0
        self.trajectories = 0

    def _check(self) -> None:
        self.trajectories += 1
        x = self.inner.world.get_arrangement(self.inner.data)
        out = x.displaced_mask(self.start, DISPLACED_POSITION, DISPLACED_ROTATION)
        self.displaced |= sum(1 << int(i) for i in np.flatnonzero(out))

    def follow(self, trajectory: Any) -> None:
        try:
            self.inner.follow(trajectory)
        finally:
            self._check()

    def read_joints(self) -> np.ndarray:
        return self.inner.read_joints()

    def stop(self) -> None:
        self.inner.stop()

    def recover(self) -> None:
        self.inner.recover()
        self._check()

    def observe_arrangement(self) -> Arrangement | None:
        return self.inner.observe_arrangement()

    def move_to(self, q: np.ndarray, speed_factor: float = 0.2) -> None:
        from execution.backend import move_to

        move_to(self, q, speed_factor)


def _blind(predicted: Arrangement | None, clock: float) -> None:
    return None


def _no_replan(vertex: int, observed: Arrangement, paid: int, **kw: Any) -> Plan | None:
    return None


def execute(
    planner: Any,
    belief: Belief,
    mp_: MethodPlan,
    world: TrueWorld,
    loop: str,
    truth_levels: Sequence[int],
    truth_risks: np.ndarray,
    camera_seed: int = 0,
    budget_s: float = 300.0,
) -> dict[str, Any]:
    """Execute the method's plan in ``world`` (module docstring, steps 4-5); the outcome fields of a record."""
    from execution.replanning import PlannerReplanner
    from planning.baselines import SEARCH_METHODS

    assert mp_.plan is not None
    inner = world.backend()
    gt = GroundTruthBackend(inner)
    names = belief.scene.object_names
    replanner: Any = _no_replan
    observer: Any = _blind
    robot = planner.options.rollout.robot  # the executor reads the planner's robot section
    opts = ExecutorOptions(robot=robot, max_recoveries=0)
    if loop == "closed":
        from perception.simcamera import SimulatedCamera
        from perception.tracking import CameraObserver, ObjectTracker, simulated_capture

        if belief.built is None:
            raise CascoError("a closed loop needs a perceived belief (its supports and segmentation)")
        camera = SimulatedCamera(T_base_camera=belief.camera_pose, seed=int(camera_seed))
        tracker = ObjectTracker(belief.scene, belief.built.segmentation.supports, segmentation=belief.segmentation)
        observer = CameraObserver(tracker, simulated_capture(camera, inner), joints=inner.read_joints)
        opts = ExecutorOptions(robot=robot)
        if mp_.method in SEARCH_METHODS:
            replanner = PlannerReplanner(planner, search=method_search_options(mp_.method, budget_s))
        else:
            replanner = StaticReplanner(planner, mp_.method)
    executor = Executor(gt, [float(r) for r in belief.risks], names, opts, observer=observer)
    t0 = time.perf_counter()
    failure = None
    try:
        report = executor.run(mp_.plan, replanner, start_arrangement=belief.scene.arrangement())
    except ExecutionError as e:
        report = e.report
    except Exception as e:  # an error of tracking or replanning ends the run, recorded; what it displaced counts
        report, failure = None, f"error: {type(e).__name__}: {e}"
    finally:
        close = getattr(replanner, "close", None)
        if close is not None:
            close()
    status = report.status if report is not None else "error"
    if failure is None and status != "reached_goal":
        failure = f"{status}: {report.error}" if report is not None and report.error else status
    true_planned = 0
    for i in bits(mp_.planned_set):
        j = belief.truth_index[i] if i < len(belief.truth_index) else -1
        if j >= 0:
            true_planned |= 1 << j
    displaced = gt.displaced
    unplanned = displaced & ~true_planned
    by_level = [0] * LEVELS
    for i in bits(unplanned):
        by_level[int(truth_levels[i])] += 1
    realized = pay_once_risk(displaced, [float(r) for r in truth_risks])
    planned = mp_.planned_risk if mp_.planned_risk is not None else 0.0
    return dict(
        goal_reached=status == "reached_goal",
        status=status,
        failure=failure,
        realized_risk=realized,
        realized_above_planned=bool(realized > planned + 1e-9),
        displaced=bits(displaced),
        planned_true=bits(true_planned),
        unplanned=bits(unplanned),
        unplanned_by_level=by_level,
        planned_not_displaced=bits(true_planned & ~displaced),
        replans=0 if report is None else sum(r.cause != "blocked" for r in report.replans),
        recoveries=0 if report is None else len(report.recoveries),
        edges_executed=0 if report is None else len(report.edges),
        execution_time_s=time.perf_counter() - t0,
    )


def method_search_options(method: str, budget_s: float) -> Any:
    """The search options ``run_method`` plans ``method`` with (for its replans)."""
    base = _search_options(budget_s)
    return {
        "direct_only_dynamic": replace(base, heuristic="mcr", cost_mode="direct_only", batch_size=1),
        "casco_dijkstra": replace(base, heuristic="zero", cost_mode="full", batch_size=1),
        "casco_hmcr": replace(base, heuristic="mcr", cost_mode="full", batch_size=1),
        "casco_certain": replace(base, heuristic="certain", cost_mode="full"),
    }[method]


# ----------------------------------------------------------------------------- records


@dataclass
class GapConfig:
    """One evaluation configuration (its ``name`` enters every record's key)."""

    n_nodes: int = 1200
    n_routes: int = 30
    budget_s: float = 300.0
    error: ModelError = field(default_factory=ModelError)

    @property
    def name(self) -> str:
        return f"N{self.n_nodes}-K{self.n_routes}-B{self.budget_s:g}-{self.error.name}"


def record_key(r: dict) -> tuple:
    return (r["family"], int(r["instance"]), int(r["world"]), r["method"], r["loop"], r["config"])


def instance_records(
    family: str,
    instance: int,
    methods: Sequence[str],
    worlds: Sequence[int],
    loops: Sequence[str],
    config: GapConfig,
    cache_dir: str | None,
    skip: Callable[[dict], bool] = lambda r: False,
) -> Iterator[dict]:
    """Every record of one instance: perceive once, plan with each method, execute in each world and loop.

    ``skip(key fields)`` says which runs are already recorded; a method all of whose runs are is not
    planned again."""
    from casco_robot.instances import benchmark_instance
    from planning.baselines import StaticLabels
    from planning.planner import Planner, PlannerOptions
    from planning.roadmap import RoadmapParams
    from risk.report import risks_vector

    truth = benchmark_instance(family, instance)
    truth_risks = risks_vector(truth)
    truth_levels = [int(o.risk_level or 0) for o in truth.objects]  # risks_vector checked they are set
    base = dict(
        family=family,
        instance=int(instance),
        config=config.name,
        layout_seed=int(truth.metadata.get("seed") or 0),
        true_objects=truth.object_names,
        true_risks=truth_risks.tolist(),
        done=True,
    )

    def keyed(method: str, world: int, loop: str) -> dict:
        return dict(base, method=method, world=int(world), loop=loop)

    todo = [(m, w, lp) for m in methods for w in worlds for lp in loops if not skip(keyed(m, w, lp))]
    if not todo:
        return
    try:
        belief = perceive(truth, family, seed=int(instance))
    except PerceptionFailure as e:
        for m, w, lp in todo:
            yield dict(keyed(m, w, lp), perceived=False, failure=f"perception: {e}", goal_reached=False)
        return
    perceived = dict(
        perceived=True,
        perceived_objects=belief.scene.object_names,
        perceived_risks=belief.risks.tolist(),
        truth_index=belief.truth_index,
        missed_objects=[truth.object_names[j] for j in range(len(truth.objects)) if j not in belief.truth_index],
        perception_time_s=belief.seconds,
    )
    params = RoadmapParams(n_nodes=config.n_nodes, n_routes=config.n_routes, seed=0, workers=1)
    draws: dict[int, TrueWorld] = {}
    try:
        planner = Planner(
            belief.scene, belief.risks, PlannerOptions(roadmap=params, cache_dir=cache_dir, progress=False)
        )
    except CascoError as e:
        for m, w, lp in todo:
            yield {
                **keyed(m, w, lp),
                **perceived,
                "failure": f"planner setup: {type(e).__name__}: {e}",
                "goal_reached": False,
            }
        return
    try:
        labels = None
        for m in methods:
            runs = [(w, lp) for mm, w, lp in todo if mm == m]
            if not runs:
                continue
            if m in STATIC_METHODS and labels is None:
                labels = StaticLabels(planner)
            mp_ = plan_method(planner, m, config.budget_s, labels)
            planned = dict(
                plan_status=mp_.status,
                path=[] if mp_.plan is None else mp_.plan.vertices,
                planned_cost=mp_.planned_cost,
                planned_risk=mp_.planned_risk,
                planned_set=bits(mp_.planned_set),
                planning_time_s=mp_.planning_time_s,
                rollouts=mp_.rollouts,
                belief_failure=mp_.belief_failure,
            )
            for w, lp in runs:
                r = {**keyed(m, w, lp), **perceived, **planned}
                if mp_.plan is None:
                    yield dict(r, failure=f"no plan ({mp_.status})", goal_reached=False)
                    continue
                if w not in draws:
                    try:
                        draws[w] = draw_world(truth, config.error, instance, w)
                    except CascoError as e:
                        yield dict(r, failure=f"true world: {e}", goal_reached=False)
                        continue
                tw = draws[w]
                r |= dict(
                    world_redraws=tw.redraws,
                    world_rest_motion_m=tw.rest_motion_m,
                    mass_factors=tw.mass.tolist(),
                    friction_factors=tw.friction.tolist(),
                    rolling_factors=tw.rolling.tolist(),
                )
                seed = int(np.random.SeedSequence((int(instance), int(w), 1)).generate_state(1)[0])
                r |= execute(planner, belief, mp_, tw, lp, truth_levels, truth_risks, seed, config.budget_s)
                yield r
    finally:
        planner.close()


def _pool_job(job: tuple) -> list[dict]:
    from experiments.runner import _set_parent_death_signal

    _set_parent_death_signal()
    family, instance, methods, worlds, loops, config, cache_dir, done = job
    return list(
        instance_records(family, instance, methods, worlds, loops, config, cache_dir, lambda r: record_key(r) in done)
    )


def run(
    out: Path,
    families: Sequence[str],
    instances: Sequence[int],
    methods: Sequence[str],
    worlds: int,
    loops: Sequence[str],
    config: GapConfig,
    cache_dir: str | None,
    workers: int = 1,
    progress: bool = True,
) -> dict[str, Any]:
    """Every pending run into ``out`` (the results file); {"records", "wall_time_s"}. With ``workers`` > 1
    one (family, instance) job per worker process, whose records go to the driver when the job is done
    (an interrupted job is redone); the driver writes every record."""
    from tqdm import tqdm

    from experiments.runner import ResultsWriter

    out.parent.mkdir(parents=True, exist_ok=True)
    writer = ResultsWriter(out, key=record_key)

    def recorded(r: dict) -> bool:
        return record_key(r) in writer.done

    t0 = time.perf_counter()
    ws = list(range(worlds))
    total = len(families) * len(instances) * len(methods) * worlds * len(loops)
    bar = tqdm(total=total, desc="gap", unit="run", disable=not progress)
    bar.update(len(writer.done))
    n = 0
    try:
        if workers <= 1:
            for fam in families:
                for i in instances:
                    for r in instance_records(fam, i, methods, ws, loops, config, cache_dir, recorded):
                        n += writer.append(r)
                        bar.update(1)
        else:
            jobs = []  # one per instance: it perceives once and builds its roadmap once for every method
            for fam in families:
                for i in instances:
                    if any(
                        not recorded(dict(family=fam, instance=i, world=w, method=m, loop=lp, config=config.name))
                        for m in methods
                        for w in ws
                        for lp in loops
                    ):
                        jobs.append((fam, i, list(methods), ws, list(loops), config, cache_dir, set(writer.done)))
            with mp.get_context("spawn").Pool(workers, maxtasksperchild=1) as pool:
                for rs in pool.imap_unordered(_pool_job, jobs):
                    for r in rs:
                        if writer.append(r):
                            n += 1
                            bar.update(1)
    finally:
        bar.close()
    return {"records": n, "wall_time_s": time.perf_counter() - t0}


def read_records(path: Path) -> list[dict]:
    from experiments.runner import load_done

    return list(load_done(path, record_key).values())


# ----------------------------------------------------------------------------- report


def _mean(xs: Sequence[float]) -> float:
    return float(np.mean(xs)) if len(xs) else math.nan


def _f(x: float | None, digits: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def executed(r: dict) -> bool:
    """A run whose plan was executed in its true world (perception and planning succeeded)."""
    return "realized_risk" in r


def _missed(r: dict) -> set[int]:
    """True object indices perception did not see (no perceived object is theirs)."""
    return {r["true_objects"].index(n) for n in r.get("missed_objects", [])}


def summary(records: list[dict], reference: str = REFERENCE) -> list[dict]:
    """One row per (family, method, loop): the report's numbers (see :func:`report_section`)."""
    from experiments.report import paired_ci

    rows = []
    order = [m for m in GAP_METHODS if any(r["method"] == m for r in records)]
    order += sorted({r["method"] for r in records} - set(order))
    for fam in sorted({r["family"] for r in records}):
        for m in order:
            for lp in LOOPS:
                rs = [r for r in records if r["family"] == fam and r["method"] == m and r["loop"] == lp]
                if not rs:
                    continue
                ex = [r for r in rs if executed(r)]
                ref = {
                    (r["instance"], r["world"]): r
                    for r in records
                    if r["family"] == fam and r["method"] == reference and r["loop"] == lp and executed(r)
                }
                diffs = [
                    r["realized_risk"] - ref[(r["instance"], r["world"])]["realized_risk"]
                    for r in ex
                    if (r["instance"], r["world"]) in ref
                ]
                d, lo, hi, n = paired_ci(diffs)
                rows.append(
                    dict(
                        family=fam,
                        method=m,
                        loop=lp,
                        runs=len(rs),
                        perception_failed=sum(not r.get("perceived", True) for r in rs),
                        no_plan=sum(r.get("perceived", False) and not executed(r) for r in rs),
                        executed=len(ex),
                        goal_reached=sum(bool(r.get("goal_reached")) for r in rs),
                        realized_mean=_mean([r["realized_risk"] for r in ex]),
                        planned_mean=_mean([r["planned_risk"] for r in ex]),
                        delta=(d, lo, hi, n),
                        above_planned=sum(r["realized_above_planned"] for r in ex),
                        unplanned_by_level=[sum(r["unplanned_by_level"][k] for r in ex) for k in range(LEVELS)],
                        unplanned_not_perceived=sum(len(set(r["unplanned"]) & _missed(r)) for r in ex),
                        replans=sum(r.get("replans", 0) for r in ex),
                        recoveries=sum(r.get("recoveries", 0) for r in ex),
                    )
                )
    return rows


def _shown(argv: Sequence[str]) -> list[str]:
    """A command line as the report shows it: the output and cache folders named, not spelled out."""
    out, hide = [], {"--out": "OUT", "--cache-dir": "CACHE", "--report-path": "REPORT", "--report": "REPORT"}
    for k, a in enumerate(argv):
        out.append(hide[argv[k - 1]] if k and argv[k - 1] in hide and not a.startswith("-") else a)
    return out


def report_section(records: list[dict], runs: list[dict] | None = None) -> str:
    """The markdown section of docs/benchmarks.md, every number from ``records``."""
    from experiments.report import METHOD_NAMES

    rows = summary(records)
    configs = sorted({r["config"] for r in records})
    fams = sorted({r["family"] for r in records})
    inst = {f: sorted({r["instance"] for r in records if r["family"] == f}) for f in fams}
    worlds = sorted({r["world"] for r in records})
    lines = [
        SECTION_BEGIN,
        "",
        "## The reality gap: plans on the perceived scene, executed in perturbed true worlds",
        "",
        "`casco-robot bench gap` (`experiments/reality_gap.py`, whose docstring says how the belief, the true worlds and the two loops are made). "
        "Each method plans on the scene perception builds from the simulated camera's image of the generator's scene (label-table risks); "
        "the plan is executed in K true worlds per instance: the generator's scene with masses, frictions and rolling resistances scaled log-uniform in [1/1.5, 1.5] "
        "and poses nudged (std 3 mm, 0.03 rad yaw), seeded by (instance, world). Open loop: the planned path, no observation, no replanning; "
        "closed loop: camera tracking and replanning with the method's own planner, as the demo runs. Realized risk = pay-once risk of the true objects "
        "out of tolerance (1 cm, 10°) of their start after any trajectory, at their true levels; planned risk = the pay-once risk the method's model predicts for its plan.",
        "",
        f"- Configurations: {', '.join(configs)}; instances: "
        + "; ".join(f"{f} {inst[f][0]}..{inst[f][-1]} ({len(inst[f])})" for f in fams)
        + f"; worlds per instance: {len(worlds)}.",
    ]
    if runs:
        wall = sum(r.get("wall_time_s", 0.0) for r in runs)
        lines.append(
            f"- Wall time of the runs behind this section: {wall:.0f} s over {len(runs)} invocation(s); commands: "
            + "; ".join(f"`casco-robot bench gap {' '.join(_shown(r.get('argv', [])))}`" for r in runs)
            + "."
        )
    pf = {(r["family"], r["instance"]) for r in records if not r.get("perceived", True)}
    lines.append(
        f"- Perception failed on {len(pf)} instance(s)"
        + (": " + ", ".join(f"{f} {i}" for f, i in sorted(pf)) if pf else "")
        + "; such runs count as not reaching the goal and have no realized risk."
    )
    redraws = sum(
        r.get("world_redraws", 0)
        for r in {(r["family"], r["instance"], r["world"]): r for r in records if "world_redraws" in r}.values()
    )
    lines.append(f"- True worlds redrawn for not resting: {redraws}.")
    lines += [
        "- Δ realized risk: method − CaSCo (the planner's defaults, CaSCo-Dijkstra) on the same (instance, world, loop), over the runs both executed, mean and 95 % t-interval (`experiments.report.paired_ci`).",
        "- Unplanned displaced: true objects displaced that the plan did not predict, summed over the executed runs, by risk level 0/1/2/3/4; of them not perceived: those the belief does not hold at all (perception missed them).",
        "",
        "| family | method | loop | runs | goal reached | executed | realized risk (mean) | planned risk (mean) | Δ realized vs CaSCo [95% CI] (n) | realized > planned | unplanned displaced by level 0/1/2/3/4 | of them not perceived | replans | recovered faults |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        d, lo, hi, n = row["delta"]
        name = METHOD_NAMES.get(row["method"], row["method"])
        lines.append(
            f"| {row['family']} | {name} | {row['loop']} | {row['runs']} | {row['goal_reached']}/{row['runs']} | {row['executed']} | "
            f"{_f(row['realized_mean'])} | {_f(row['planned_mean'])} | {_f(d)} [{_f(lo)}, {_f(hi)}] ({n}) | "
            f"{row['above_planned']}/{row['executed']} | {'/'.join(str(k) for k in row['unplanned_by_level'])} | {row['unplanned_not_perceived']} | {row['replans']} | {row['recoveries']} |"
        )
    fails: dict[tuple[str, str, str], dict[str, int]] = {}
    for r in records:
        if r.get("failure"):
            kind = str(r["failure"]).split(":")[0]
            c = fails.setdefault((r["family"], r["method"], r["loop"]), {})
            c[kind] = c.get(kind, 0) + 1
    if fails:
        lines += [
            "",
            "Runs that did not reach the goal, by kind: "
            + "; ".join(
                f"{f} {METHOD_NAMES.get(m, m)} {lp}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items()))
                for (f, m, lp), c in sorted(fails.items())
            )
            + ".",
        ]
    lines += ["", SECTION_END]
    return "\n".join(lines)


def write_section(path: Path, section: str) -> Path:
    """Put ``section`` into the markdown file at ``path``: in place of the previous one, else at the end
    (below the hand-written marker of ``bench --report``, which keeps it). Written atomically."""
    from casco_robot.jsondoc import write_text_atomic

    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if SECTION_BEGIN in text and SECTION_END in text:
        head, rest = text.split(SECTION_BEGIN, 1)
        tail = rest.split(SECTION_END, 1)[1]
        text = head + section + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    write_text_atomic(path, text)
    return path


# ----------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    from planning.roadmap import RoadmapParams

    p = argparse.ArgumentParser(
        prog="casco-robot bench gap", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--family", nargs="+", choices=("tabletop", "shelf"), default=["tabletop", "shelf"])
    p.add_argument("--instances", default="0-9", help="instance indices: N, N-M or a comma list ('0-9')")
    p.add_argument("--worlds", type=int, default=3, help="true worlds K per instance")
    p.add_argument("--methods", nargs="+", default=list(GAP_METHODS))
    p.add_argument("--loops", nargs="+", choices=LOOPS, default=list(LOOPS))
    p.add_argument("--nodes", type=int, default=RoadmapParams().n_nodes)
    p.add_argument("--routes", type=int, default=RoadmapParams().n_routes)
    p.add_argument("--budget", type=float, default=300.0, help="per-plan search budget (s)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (one instance each)")
    p.add_argument("--out", default="bench-gap", help="results directory (gap.jsonl, gap-runs.jsonl)")
    p.add_argument("--cache-dir", default=".casco-cache", help="roadmap cache")
    p.add_argument(
        "--report",
        nargs="?",
        const="docs/benchmarks.md",
        default=None,
        metavar="FILE",
        help="write the section into FILE (default docs/benchmarks.md) after running, as `bench --report FILE`",
    )
    p.add_argument("--report-path", default=None, help=argparse.SUPPRESS)  # the spelling before, deprecated
    p.add_argument("--no-run", action="store_true", help="only write the report section")
    p.add_argument("--quiet", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``casco-robot bench gap``."""
    import json

    from experiments.cli import report_path
    from experiments.instances import parse_instances
    from experiments.records import append_record
    from planning.baselines import METHODS

    argv = list(sys.argv[1:] if argv is None else argv)
    a = _parser().parse_args(argv)
    bad = [m for m in a.methods if m not in METHODS]
    if bad:
        raise SystemExit(f"bench gap: unknown methods {bad}; methods are {list(METHODS)}")
    if a.worlds < 1 or a.workers < 1:
        raise SystemExit("bench gap: --worlds and --workers must be >= 1")
    out = Path(a.out)
    results = out / RESULTS_FILE
    cfg = GapConfig(n_nodes=a.nodes, n_routes=a.routes, budget_s=a.budget)
    if not a.no_run:
        t0 = time.time()
        try:
            res = run(
                results,
                a.family,
                parse_instances(a.instances),
                a.methods,
                a.worlds,
                a.loops,
                cfg,
                a.cache_dir,
                a.workers,
                not a.quiet,
            )
        except KeyboardInterrupt:
            print(
                f"bench gap: interrupted; finished runs are recorded in {results}; run the same command again to continue",
                file=sys.stderr,
            )
            return 130
        meta = dict(argv=argv, config=cfg.name, started=t0, wall_time_s=time.time() - t0, records=res["records"])
        append_record(out / "gap-runs.jsonl", meta)  # whole or not at all, OutputError naming the file
        if not a.quiet:
            print(f"bench gap: {res['records']} runs in {meta['wall_time_s']:.0f} s -> {results}")
    if a.report or a.no_run or a.report_path:
        records = read_records(results)
        runs_file = out / "gap-runs.jsonl"
        runs = (
            [json.loads(x) for x in runs_file.read_text(encoding="utf-8").splitlines() if x.strip()]
            if runs_file.exists()
            else []
        )
        path = write_section(report_path(a), report_section(records, runs))
        if not a.quiet:
            print(f"report: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
