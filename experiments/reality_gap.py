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
from casco_robot.model_error import REST_SECONDS, REST_TOLERANCE_M, ModelError
from casco_robot.objectsets import bits, pay_once_risk
from casco_robot.scene import Arrangement
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from experiments.gap_belief import (
    SHELF_CAMERA_EYE,
    SHELF_CAMERA_TARGET,
    SHELF_CROP,
    TARGET_RADIUS,
    Belief,
    PerceptionFailure,
    camera_pose,
    identity_belief,
    perceive,
)
from experiments.gap_report import (
    GAP_METHODS,
    LEVELS,
    LOOPS,
    REFERENCE,
    SECTION_BEGIN,
    SECTION_END,
    executed,
    report_section,
    summary,
    write_section,
)
from experiments.gap_static import StaticReplanner, predict
from experiments.gap_worlds import (
    DISPLACED_POSITION,
    DISPLACED_ROTATION,
    GroundTruthBackend,
    TrueWorld,
    draw_world,
    rest_motion,
)

# the names the modules split from this one define, importable from here as before
__all__ = [
    "DISPLACED_POSITION",
    "DISPLACED_ROTATION",
    "GAP_METHODS",
    "LEVELS",
    "LOOPS",
    "REFERENCE",
    "REST_SECONDS",
    "REST_TOLERANCE_M",
    "SECTION_BEGIN",
    "SECTION_END",
    "SHELF_CAMERA_EYE",
    "SHELF_CAMERA_TARGET",
    "SHELF_CROP",
    "StaticReplanner",
    "TARGET_RADIUS",
    "Belief",
    "GroundTruthBackend",
    "ModelError",
    "PerceptionFailure",
    "TrueWorld",
    "camera_pose",
    "draw_world",
    "executed",
    "identity_belief",
    "perceive",
    "report_section",
    "rest_motion",
    "summary",
    "write_section",
]

STATIC_METHODS = ("uniform_mcr", "weighted_static_mcr")
# Risk-bounded CaSCo (planning/hypotheses.py): CaSCo-Dijkstra over M physics hypotheses drawn from the model
# error the true worlds are drawn from (the nominal scene one of them), an edge failing when any member fails
# ("any"), or when more than a quarter of them have failed (the "s" methods: "share", 0.25).
HYPOTHESIS_METHODS = {
    "casco_hyp4": (4, "any"),
    "casco_hyp8": (8, "any"),
    "casco_hyp4s": (4, "share"),
    "casco_hyp8s": (8, "share"),
}
RESULTS_FILE = "gap.jsonl"


def base_method(method: str) -> str:
    """The planning method a gap method runs (a hypothesis method runs CaSCo-Dijkstra on its ensemble)."""
    return "casco_dijkstra" if method in HYPOTHESIS_METHODS else method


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
    extra: dict[str, Any] = field(default_factory=dict)  # a hypothesis method's: members, setup time, member rollouts


def _search_options(budget_s: float) -> Any:
    from planning.planner import planner_search_options

    return planner_search_options(time_budget_s=budget_s, batch_size=1)  # the runner's


def plan_method(planner: Any, method: str, budget_s: float, labels: Any = None) -> MethodPlan:
    """Plan with ``method`` on the planner's belief (module docstring, step 2)."""
    from planning.baselines import SEARCH_METHODS, run_method

    members, rule = HYPOTHESIS_METHODS.get(method, (1, "any"))
    extra: dict[str, Any] = {}
    t0 = time.perf_counter()
    hyp = planner.options.hypotheses
    if (hyp.members, hyp.failure_rule) != (members, rule):
        hyp = replace(hyp, members=members, failure_rule=rule, failure_share=0.25)
        planner.options = replace(planner.options, hypotheses=hyp)
        planner.fresh_model()
    elif method in SEARCH_METHODS or members > 1:
        planner.fresh_model()
    if members > 1:
        extra = dict(hypotheses=members, failure_rule=rule, hypothesis_setup_s=time.perf_counter() - t0)
    res = run_method(planner, base_method(method), _search_options(budget_s), labels)
    if members > 1:
        extra["member_rollouts"] = int(planner.model.stats.rollouts)
    cost = float(res.planned_cost) if np.isfinite(res.planned_cost) else None
    if not res.path:
        return MethodPlan(method, res.status, None, cost, None, 0, res.planning_time_s, int(res.rollouts), extra=extra)
    configs = planner.roadmap.configs
    failure = None
    if res.search is not None:
        s = res.search
        xs, direct, cascade = list(s.arrangements), [int(a) for a in s.direct], [int(b) for b in s.cascade]
    else:
        xs, direct, cascade, failure = predict(planner, list(res.path), planner.scene.arrangement())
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
        extra,
    )


# ----------------------------------------------------------------------------- execution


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
        from perception.observer import CameraObserver, simulated_capture
        from perception.simcamera import SimulatedCamera
        from perception.tracking import ObjectTracker

        if belief.built is None:
            raise CascoError("a closed loop needs a perceived belief (its supports and segmentation)")
        camera = SimulatedCamera(T_base_camera=belief.camera_pose, seed=int(camera_seed))
        tracker = ObjectTracker(belief.scene, belief.built.segmentation.supports, segmentation=belief.segmentation)
        observer = CameraObserver(tracker, simulated_capture(camera, inner), joints=inner.read_joints)
        opts = ExecutorOptions(robot=robot)
        if base_method(mp_.method) in SEARCH_METHODS:
            replanner = PlannerReplanner(planner, search=method_search_options(base_method(mp_.method), budget_s))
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


@dataclass
class _Truth:
    """The generator's scene of one instance, its true risks and levels, and the true worlds drawn so far."""

    family: str
    instance: int
    scene: Any
    risks: np.ndarray
    levels: list[int]
    draws: dict[int, TrueWorld] = field(default_factory=dict)

    def world(self, error: ModelError, w: int) -> TrueWorld:
        """True world ``w`` (drawn once per instance)."""
        if w not in self.draws:
            self.draws[w] = draw_world(self.scene, error, self.instance, w)
        return self.draws[w]


def _perceived_fields(truth: Any, belief: Belief) -> dict[str, Any]:
    """What a record says about the belief."""
    return dict(
        perceived=True,
        perceived_objects=belief.scene.object_names,
        perceived_risks=belief.risks.tolist(),
        truth_index=belief.truth_index,
        missed_objects=[truth.object_names[j] for j in range(len(truth.objects)) if j not in belief.truth_index],
        perception_time_s=belief.seconds,
    )


def _planned_fields(mp_: MethodPlan) -> dict[str, Any]:
    """What a record says about the method's plan."""
    return dict(
        plan_status=mp_.status,
        path=[] if mp_.plan is None else mp_.plan.vertices,
        planned_cost=mp_.planned_cost,
        planned_risk=mp_.planned_risk,
        planned_set=bits(mp_.planned_set),
        planning_time_s=mp_.planning_time_s,
        rollouts=mp_.rollouts,
        belief_failure=mp_.belief_failure,
        **mp_.extra,
    )


def _method_runs(
    planner: Any,
    belief: Belief,
    truth: _Truth,
    mp_: MethodPlan,
    runs: list[tuple[int, str]],
    head: Callable[[int, str], dict],
    config: GapConfig,
) -> Iterator[dict]:
    """The records of one method's plan, executed in each (world, loop) of ``runs``; ``head`` their key fields."""
    for w, lp in runs:
        r = head(w, lp) | _planned_fields(mp_)
        if mp_.plan is None:
            yield dict(r, failure=f"no plan ({mp_.status})", goal_reached=False)
            continue
        try:
            tw = truth.world(config.error, w)
        except CascoError as e:
            yield dict(r, failure=f"true world: {e}", goal_reached=False)
            continue
        r |= dict(
            world_redraws=tw.redraws,
            world_rest_motion_m=tw.rest_motion_m,
            mass_factors=tw.mass.tolist(),
            friction_factors=tw.friction.tolist(),
            rolling_factors=tw.rolling.tolist(),
        )
        seed = int(np.random.SeedSequence((truth.instance, int(w), 1)).generate_state(1)[0])
        r |= execute(planner, belief, mp_, tw, lp, truth.levels, truth.risks, seed, config.budget_s)
        yield r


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

    scene = benchmark_instance(family, instance)
    risks = risks_vector(scene)
    truth = _Truth(family, int(instance), scene, risks, [int(o.risk_level or 0) for o in scene.objects])
    base = dict(
        family=family,
        instance=int(instance),
        config=config.name,
        layout_seed=int(scene.metadata.get("seed") or 0),
        true_objects=scene.object_names,
        true_risks=risks.tolist(),
        done=True,
    )

    def keyed(method: str, world: int, loop: str) -> dict:
        return dict(base, method=method, world=int(world), loop=loop)

    todo = [(m, w, lp) for m in methods for w in worlds for lp in loops if not skip(keyed(m, w, lp))]
    if not todo:
        return
    try:
        belief = perceive(scene, family, seed=int(instance))
    except PerceptionFailure as e:
        for m, w, lp in todo:
            yield dict(keyed(m, w, lp), perceived=False, failure=f"perception: {e}", goal_reached=False)
        return
    perceived = _perceived_fields(scene, belief)
    params = RoadmapParams(n_nodes=config.n_nodes, n_routes=config.n_routes, seed=0, workers=1)
    try:
        planner = Planner(
            belief.scene, belief.risks, PlannerOptions(roadmap=params, cache_dir=cache_dir, progress=False)
        )
    except CascoError as e:
        for m, w, lp in todo:
            failure = f"planner setup: {type(e).__name__}: {e}"
            yield {**keyed(m, w, lp), **perceived, "failure": failure, "goal_reached": False}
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

            def head(w: int, lp: str, m: str = m) -> dict:
                return {**keyed(m, w, lp), **perceived}

            yield from _method_runs(planner, belief, truth, mp_, runs, head, config)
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
    known = [*METHODS, *HYPOTHESIS_METHODS]
    bad = [m for m in a.methods if m not in known]
    if bad:
        raise SystemExit(f"bench gap: unknown methods {bad}; methods are {known}")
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
