"""The pipeline: frames -> perception -> risk -> plan -> execute with replanning, one function.

``run_pipeline`` is what ``casco-robot demo``, ``run --recording``, ``run --camera`` and the
tests call. Each stage logs through the Rerun module and is timed; the result carries the
perceived scene, the risk report, the plan and the execution report.

The target object is chosen among the *perceived* objects: by name or label, or the one
nearest to a point (the simulated demo passes the true target's position, the way a user
would click on it).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.errors import CascoError, ConfigError
from casco_robot.rerun_log import RerunLog
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.robot_settings import RobotSettings, with_robot
from casco_robot.scene import Goal, MovableObject, Scene
from execution.backend import RobotBackend
from execution.executor import ExecutionReport, Executor, ExecutorOptions, Plan
from execution.replanning import PlannerReplanner, execution_plan
from execution.safety import objects_as_obstacles
from perception.frames import Frame
from perception.observer import CameraObserver
from perception.quality import QualityOptions, check_quality
from perception.scene_builder import SceneBuildOptions, SceneBuildResult, build_scene
from perception.settle import FrameSettle
from perception.sources import FrameSource, iter_frames
from perception.tracking import ObjectTracker, TrackingOptions
from planning.collision import StaticCollisionChecker
from planning.planner import Planner, PlannerOptions, PlanResult
from planning.search import SearchStats
from risk.estimators import FallbackChain, LabelTableEstimator, ManualEstimator
from risk.levels import RiskWeights
from risk.report import RiskEstimator, RiskReport, apply_report, risks_vector
from risk.vlm import VLMConfig, VLMEstimator

if TYPE_CHECKING:
    from execution.franka_backend import FrankaOptions
    from execution.franky_backend import FrankyOptions


class PipelineError(CascoError):
    """A pipeline stage could not proceed (no frames, no objects, unknown target, no plan)."""


TARGET_RADIUS = 0.05  # m: a target point farther than this from every perceived body names nothing perceived


def distance_to_object(obj: MovableObject, point: ArrayLike) -> float:
    """Distance (m) from ``point`` to the object's body (0 inside): boxes, cylinders and spheres
    exactly, meshes by their vertices' bounding box in the part frame (never farther than the hull)."""
    T = obj.pose.matrix()
    p_body = T[:3, :3].T @ (np.asarray(point, dtype=float) - T[:3, 3])
    best = np.inf
    for s in obj.shapes:
        Ts = s.pose.matrix()
        q = Ts[:3, :3].T @ (p_body - Ts[:3, 3])
        if s.kind == "box":
            d = float(np.linalg.norm(np.maximum(np.abs(q) - np.asarray(s.size), 0.0)))
        elif s.kind == "cylinder":
            d = float(np.hypot(max(np.hypot(q[0], q[1]) - s.size[0], 0.0), max(abs(q[2]) - s.size[1], 0.0)))
        elif s.kind == "sphere":
            d = max(float(np.linalg.norm(q)) - s.size[0], 0.0)
        else:
            v = np.asarray(s.vertices, dtype=float)
            d = float(np.linalg.norm(np.maximum(np.maximum(v.min(axis=0) - q, q - v.max(axis=0)), 0.0)))
        best = min(best, d)
    return best


def perceived_listing(scene: Scene) -> str:
    """One line naming every perceived object: name (label) at x, y, z."""
    if not scene.objects:
        return "nothing"
    return "; ".join(
        f"{o.name} ({o.label}) at ({o.pose.position[0]:.3f}, {o.pose.position[1]:.3f}, {o.pose.position[2]:.3f})"
        for o in scene.objects
    )


@dataclass
class TargetSpec:
    """Which perceived object to reach: ``name``, or ``label`` (the one nearest to ``point`` among
    several), or just ``point``. A point must lie within ``radius`` of the chosen object's body:
    the target is never silently swapped for whatever happens to be nearest."""

    name: str | None = None
    label: str | None = None
    point: tuple[float, float, float] | None = None
    standoff: float = 0.02  # m, pre-grasp distance from the object's surface
    radius: float = TARGET_RADIUS

    def choose(self, scene: Scene) -> str:
        """The target's name; PipelineError (one line listing what was perceived) when it was not perceived."""
        objs = scene.objects
        seen = perceived_listing(scene)
        if not objs:
            raise PipelineError("perception found no movable objects, so there is no target to reach")
        if self.name is not None:
            if self.name not in scene.object_names:
                raise PipelineError(f"target {self.name!r} was not perceived; perceived: {seen}")
            return self.name
        cands = objs
        if self.label is not None:
            cands = [o for o in objs if o.label == self.label]
            if not cands:
                raise PipelineError(f"no perceived object has label {self.label!r}; perceived: {seen}")
        if self.point is None:
            if len(cands) > 1:
                what = (
                    f"{len(cands)} perceived objects have label {self.label!r}"
                    if self.label is not None
                    else "several objects were perceived"
                )
                raise PipelineError(f"{what}: say which one to reach with a target name or a point; perceived: {seen}")
            return cands[0].name
        p = np.asarray(self.point, dtype=float)
        d = [distance_to_object(o, p) for o in cands]
        k = int(np.argmin(d))
        if d[k] > self.radius:
            what = f"object labelled {self.label!r}" if self.label is not None else "perceived object"
            raise PipelineError(
                f"no {what} within {self.radius * 100:.0f} cm of the target point ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) "
                f"(nearest: {cands[k].name}, {d[k] * 100:.1f} cm away); perceived: {seen}"
            )
        return cands[k].name


@dataclass
class PipelineOptions:
    """Everything a run needs besides its frame source and backend.

    ``frames``: frames fused by perception. ``estimator``: the risk estimator chain, as for
    ``casco-robot risk``; ``weights``: w_0..w_4 of the risk levels. ``expected_objects``: objects
    the task expects (a recording's task says); fewer perceived warns, far fewer fails.
    ``observer(perceived_scene, scene_build_result, backend, log)`` makes the executor's observer
    (camera tracking); None: the backend observes. ``execute``: False plans only.
    ``robot``: the robot section. The planner's rollouts and the executor read this one object
    (their ``robot`` fields are pointed at it), so they cannot disagree.
    ``confirm(preview)``: asked before the arm's first motion with the plan's preview (the real robot's
    confirmation; execution.Executor); None: no question (the simulated robot).
    """

    robot: RobotSettings = field(default_factory=RobotSettings)
    planner: PlannerOptions = field(default_factory=PlannerOptions)
    executor: ExecutorOptions = field(default_factory=ExecutorOptions)
    perception: SceneBuildOptions = field(default_factory=SceneBuildOptions)
    quality: QualityOptions = field(default_factory=QualityOptions)
    tracking: TrackingOptions = field(default_factory=TrackingOptions)
    target: TargetSpec = field(default_factory=TargetSpec)
    frames: int = 1
    estimator: str = "table"
    weights: tuple[float, ...] = (0.0, 1.0, 3.0, 10.0, 30.0)
    execute: bool = True
    progress: bool = True
    expected_objects: int | None = None
    observer: Callable[..., Any] | None = None
    confirm: Callable[[str], bool] | None = None

    def __post_init__(self) -> None:
        # one robot section: the planner's rollouts and the executor read it, none keeps its own
        rollout = with_robot(self.planner.rollout, self.robot)
        if rollout is not self.planner.rollout:
            self.planner = replace(self.planner, rollout=rollout)
        self.executor = with_robot(self.executor, self.robot)

    def validate(self) -> None:
        """ConfigError naming the value that means nothing (the option objects check their own)."""
        if self.frames < 1:
            raise ConfigError(f"frames must be >= 1, got {self.frames!r}")
        if self.expected_objects is not None and self.expected_objects < 1:
            raise ConfigError(f"expected_objects must be >= 1 (or absent), got {self.expected_objects!r}")
        try:
            RiskWeights.from_sequence(self.weights)
        except CascoError as e:
            raise ConfigError(f"weights: {e}") from None


@dataclass
class PipelineResult:
    """What a run produced: the perceived scene (levels applied, goal set), r_i, the risk report,
    the plan (``planning.PlanResult``), the execution report (None when planning only), seconds
    per stage, and the target object's name."""

    scene: Scene  # the perceived scene, risk levels applied, goal set
    risks: np.ndarray
    risk_report: RiskReport
    plan: PlanResult
    execution: ExecutionReport | None
    timings: dict[str, float]
    target: str
    warnings: list[str] = field(default_factory=list)  # degraded-frame warnings

    def summary(self) -> str:
        """The final summary table: objects, levels, displaced (planned / realized), risk, time per stage."""
        s = self.scene
        res = self.plan.search
        planned = 0
        for a, b in zip(res.direct, res.cascade):
            planned |= a | b
        realized = self.execution.displaced if self.execution is not None else 0
        rows = [f"{'object':<24} {'label':<16} {'level':>5} {'risk':>6}  {'planned':<8} {'realized':<8}"]
        for i, o in enumerate(s.objects):
            mark = "target" if o.name == self.target else ""
            p = "direct" if any(d >> i & 1 for d in res.direct) else ("cascade" if planned >> i & 1 else "")
            r = "moved" if realized >> i & 1 else ""
            rows.append(f"{o.name:<24} {o.label:<16} {o.risk_level!s:>5} {self.risks[i]:>6.1f}  {p:<8} {r:<8} {mark}")
        st = res.stats
        rows.append("")
        rows.append(
            f"plan: {res.status}, {len(res.path) - 1 if res.path else 0} edges, planned risk {res.cost:.1f}; {st.rollouts} rollouts, {st.shortcuts} shortcuts, {st.distinct_states} states"
        )
        if self.execution is not None:
            e = self.execution
            rows.append(
                f"execution: {e.status}, {len(e.edges)} edges executed, {len(e.replans)} replans, "
                f"{len(e.recoveries)} recovered faults, realized risk {e.realized_risk:.1f}"
            )
            if e.error and not e.reached_goal:
                rows.append(f"  {e.error}")
        rows.append("time per stage: " + ", ".join(f"{k} {v:.2f} s" for k, v in self.timings.items()))
        return "\n".join(rows)


def _weights(values: Sequence[float]) -> RiskWeights:
    return RiskWeights.from_sequence(values)


def assess_risk(scene: Scene, estimator: str, weights: RiskWeights) -> tuple[Scene, RiskReport, np.ndarray]:
    """Apply the estimator chain (e.g. "table", "manual,table") and return (scene with levels, report, r)."""
    chain: list[RiskEstimator] = []
    for kind in [k.strip() for k in estimator.split(",") if k.strip()]:
        if kind == "table":
            chain.append(LabelTableEstimator())
        elif kind == "manual":
            chain.append(ManualEstimator("default"))
        elif kind == "vlm":
            chain.append(VLMEstimator(VLMConfig.from_env()))
        else:
            raise PipelineError(f"unknown risk estimator {kind!r}; use table, manual, vlm or a comma-separated chain")
    est = chain[0] if len(chain) == 1 else FallbackChain(chain)
    report = est.assess(scene)
    scene = apply_report(scene, report)
    return scene, report, risks_vector(scene, weights)


def to_execution_plan(plan_result: PlanResult) -> Plan:
    """The executor's Plan of a planner's PlanResult."""
    return execution_plan(plan_result)


def run_pipeline(
    frames_or_source: Sequence[Frame] | FrameSource,
    make_backend: Callable[[Scene], RobotBackend] | None,
    options: PipelineOptions | None = None,
    log: RerunLog | None = None,
    scene_options: SceneBuildOptions | None = None,
) -> PipelineResult:
    """Run every stage. ``frames_or_source`` is a list of Frames or a FrameSource;
    ``make_backend(perceived_scene)`` returns the robot backend (None: plan only)."""
    opt = options or PipelineOptions()
    log = log or RerunLog()
    timings: dict[str, float] = {}

    t = time.perf_counter()
    frames = (
        list(frames_or_source)
        if isinstance(frames_or_source, Sequence)
        else list(iter_frames(frames_or_source, opt.frames))
    )
    if not frames:
        raise PipelineError("the frame source delivered no frames")
    for k, f in enumerate(frames):
        log.log_frame(
            k,
            f.color,
            f.depth,
            f.intrinsics,
            f.T_base_camera,
            f.instance_ids + 1 if f.instance_ids is not None else None,
        )
    sb = scene_options or replace(opt.perception, q_start=tuple(Q_HOME.tolist()), progress=opt.progress)
    built = build_scene(frames, sb)
    timings["perception"] = time.perf_counter() - t
    log.at_frame(len(frames) - 1)
    log.log_segments(len(frames) - 1, [seg.points for seg in built.segments], [o.label for o in built.scene.objects])

    warned = check_quality(
        frames, built.segmentation.supports, len(built.scene.objects), opt.expected_objects, opt.quality
    )
    for w in warned:
        log.log_event(0.0, w, "WARN")

    t = time.perf_counter()
    target = opt.target.choose(built.scene)
    scene = built.scene
    scene.goal = Goal.at_object(target, standoff=opt.target.standoff)
    weights = _weights(opt.weights)
    scene, report, risks = assess_risk(scene, opt.estimator, weights)
    timings["risk"] = time.perf_counter() - t
    log.log_scene(scene)

    t = time.perf_counter()
    planner = Planner(scene, risks, opt.planner)
    try:
        robot = default_robot()
        rm = planner.roadmap
        tcp = np.array([robot.fk(q)[:3, 3] for q in rm.configs])
        log.log_roadmap(tcp, np.asarray(rm.edges()))
        log.log_routes([tcp[np.asarray(r)] for r in rm.routes])
        plan = _plan_with_logging(planner, log)
        timings["planning"] = time.perf_counter() - t
        if not plan.found:
            raise PipelineError(no_plan_message(plan, planner.options.rollout.robot.force_limit))
        log.log_path(tcp[np.asarray(plan.path)])
        for k, x in enumerate(plan.search.arrangements):
            log.at_search(plan.search.stats.iterations + k + 1)
            log.log_arrangement(x)

        execution = None
        if opt.execute and make_backend is not None:
            t = time.perf_counter()
            backend = make_backend(scene)
            observer = opt.observer(scene, built, backend, log) if opt.observer is not None else None
            executor = Executor(
                backend,
                risks,
                scene.object_names,
                opt.executor,
                rerun=log,
                robot=robot,
                base_T=scene.robot_base.matrix(),
                observer=observer,
                # the move to the start, re-sync segments and back-offs: checked like the roadmap's edges
                static_check=StaticCollisionChecker(scene, robot, planner.options.roadmap.collision),
                confirm=opt.confirm,
                # the move to the start is in no plan: it must touch no object either
                start_check=StaticCollisionChecker(
                    objects_as_obstacles(scene), robot, planner.options.roadmap.collision
                ),
            )

            # vanished objects are left out of the replan's scene, edges a recovered fault stopped are blocked
            with PlannerReplanner(planner) as replan:
                execution = executor.run(to_execution_plan(plan), replan, start_arrangement=scene.arrangement())
            timings["execution"] = time.perf_counter() - t
    finally:
        planner.close()
    return PipelineResult(scene, risks, report, plan, execution, timings, target, warned)


def _plan_with_logging(planner: Planner, log: RerunLog) -> PlanResult:
    base = planner.options.search

    def on_iteration(stats: SearchStats) -> None:
        log.log_search(stats.iterations, stats.distinct_states, stats.rollouts, stats.lower_bound, stats.upper_bound)
        if base.on_iteration is not None:
            base.on_iteration(stats)

    return planner.plan(replace(base, on_iteration=on_iteration))


def no_plan_message(plan: PlanResult, force_limit: float | None) -> str:
    """One line saying why no route was found: the search's status and its failed transitions by kind."""
    st = plan.search.stats
    msg = f"no plan: search ended with status {plan.search.status!r} after {st.rollouts} rollouts"
    if st.failure_kinds:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(st.failure_kinds.items(), key=lambda kv: -kv[1]))
        msg += f"; failed transitions: {kinds}"
        if force_limit is not None and "blocked" in st.failure_kinds:
            msg += f" (a contact force above --force-limit {force_limit:g} N counts as blocked)"
        if "target_displaced" in st.failure_kinds:
            msg += " (target_displaced: a route may not push the object it goes to grasp)"
    return msg


def franka_factory(
    address: str,
    planner: PlannerOptions,
    options: FrankaOptions | None = None,
    module: Any = None,
    franky: FrankyOptions | None = None,
) -> Callable[[Scene], RobotBackend]:
    """``make_backend`` for a Franka at ``address`` that reads the planner's robot section (``[robot]``,
    ``--force-limit``): one force limit, so the planner only plans pushes the robot's reflexes allow,
    and the robot stops where the planner's model says "blocked". ``options.backend`` chooses the
    library: "franky" (default; ``franky``: its FrankyOptions, the ``[franky]`` table) or
    "pylibfranka" (``options``' other fields). ``module`` replaces the library (tests)."""
    from execution.franka_backend import FrankaOptions
    from execution.franky_backend import FrankyOptions

    fopt = with_robot(options or FrankaOptions(), planner.rollout.robot)
    if fopt.backend == "franky":
        from execution.franky_backend import FrankyBackend

        kopt = with_robot(franky or FrankyOptions(), planner.rollout.robot)
        return lambda scene: FrankyBackend(address, kopt, module=module)
    from execution.franka_backend import FrankaBackend

    return lambda scene: FrankaBackend(address, fopt, module=module)


# ----------------------------------------------------------------------------- simulated world


def camera_observer(
    capture: Callable[[RobotBackend], Callable[[], list[Frame]]],
    options: TrackingOptions | None = None,
    settle: FrameSettle | None = None,
) -> Callable[..., CameraObserver]:
    """``PipelineOptions.observer`` for a camera: track the perceived objects in the frames ``capture(backend)``
    returns after each edge (perception.tracking), starting from the supports perception found; the arm's
    points are masked at the backend's measured joints. ``settle``: first wait until consecutive frames
    show the scene still (``frame_settle``: the real robot's camera); None: track the first capture."""

    def make(scene: Scene, built: SceneBuildResult, backend: RobotBackend, log: RerunLog) -> CameraObserver:
        tracker = ObjectTracker(scene, built.segmentation.supports, options)
        # the backend's joints: the arm's points are masked
        return CameraObserver(tracker, capture(backend), rerun=log, joints=backend.read_joints, settle=settle)

    return make


def frame_settle(robot: RobotSettings) -> FrameSettle:
    """The robot section's settle rule on a camera: ``settle_frames`` consecutive frames whose depth
    changed by less than ``settle_frame_motion`` from the one before, waited for at most ``settle_cap``."""
    return FrameSettle(robot.settle_frame_motion, robot.settle_frames, robot.settle_cap)
