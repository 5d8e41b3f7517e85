"""Camera tracking over executed pushes (``python -m experiments.bench_perception --only tracking
[--push-edges 20]``): seeded tabletop scenes, an edge that pushes an object executed on the simulated
backend, the arm rendered and masked, the tracker's poses against the simulator's; a lost object and
a blocked arm are counted as the executor would meet them (docs/perception.md, "Tracking").
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.geometry import quat_angle, quat_to_matrix
from casco_robot.robot import Q_HOME, Robot, default_robot
from casco_robot.scenarios import tabletop_instance
from casco_robot.scene import Arrangement, Scene
from casco_robot.timing import time_edge
from execution.backend import BackendError
from execution.sim_backend import SimulatedBackend
from experiments.perception_probe import HIDDEN_PIXELS, _Clock, _hulls, _ms, visible_pixels
from perception.evaluation import match_objects, tracking_observer
from perception.observation import Observation
from perception.observer import simulated_capture
from perception.scene_builder import build_scene
from perception.simcamera import SimulatedCamera
from perception.tracking import ObjectTracker
from planning.rollout import MujocoTransitionModel, RolloutOptions
from planning.transition import Transition


def _push_waypoints(x: float, y: float) -> list[tuple[float, float, float]]:
    """A sweep along +y at hand height 3 cm from outside the clutter to the object at (x, y)."""
    return [(x, -0.36, 0.25), (x, -0.36, 0.03), (x, y + 0.02, 0.03), (x, y + 0.02, 0.25)]


@dataclasses.dataclass
class _TrackingTally:
    """What :func:`tracking` collects over its scenes and edges."""

    pos_err: list[float] = dataclasses.field(default_factory=list)
    rot_err: list[float] = dataclasses.field(default_factory=list)
    est_s: list[float] = dataclasses.field(default_factory=list)
    est_cpu: list[float] = dataclasses.field(default_factory=list)
    cap_s: list[float] = dataclasses.field(default_factory=list)
    phases: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    confusion: dict[tuple[str, str], int] = dataclasses.field(default_factory=dict)
    worst: list[str] = dataclasses.field(default_factory=list)
    with_pred: list[bool] = dataclasses.field(default_factory=list)
    was_tracked: list[bool] = dataclasses.field(default_factory=list)
    pushes: int = 0
    edges: int = 0
    scenes: int = 0
    faults: list[str] = dataclasses.field(
        default_factory=list
    )  # edges the arm was stopped on (recovered, backed off, observed)


@dataclasses.dataclass
class _TrackingScene:
    """One tabletop instance of :func:`tracking`: the true and the perceived scene, the fixed push, the
    simulated robot and camera, the tracker and the planner's model of the perceived scene."""

    index: int  # the instance's seed
    truth: Scene
    perceived: Scene
    qs: list[np.ndarray]  # the push's waypoint configurations
    sim: SimulatedBackend
    cam: SimulatedCamera
    truth_of: Callable[[Any, Any], Arrangement]
    tracker: ObjectTracker
    model: MujocoTransitionModel
    capture: Callable[[], Any]


def tracking(push_edges: int) -> None:
    """Camera tracking over executed pushes in tabletop instances: each edge executed on the
    simulated robot; after it the simulated camera renders the true world and the tracker
    estimates every perceived object's pose starting from the planner's prediction (the perceived
    scene's rollout of the edge from the last tracked arrangement, as the executor would give it;
    the last tracked arrangement where that rollout fails). Ground truth of a perceived object = its first-view pose moved as the true
    object it stands for moved. Rotation error: a cylinder's tilt (its spin is unobservable), a
    box's whole rotation."""
    robot = default_robot()
    tally = _TrackingTally()
    seed = 0
    while tally.pushes < push_edges and seed < 200:
        truth = tabletop_instance(seed)
        seed += 1
        sc = _tracking_scene(robot, truth, seed)
        if sc is None:
            continue
        tally.scenes += 1
        try:
            _track_push(sc, tally)
        except CascoError as e:
            print(f"  scene {seed - 1}: stopped ({e})")
    _print_tracking(tally)


def _tracking_scene(robot: Robot, truth: Scene, seed: int) -> _TrackingScene | None:
    """The set-up of one instance (camera seed ``seed``); None when perception does not match every
    perceived object to a true one or the push has no IK solution."""
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    cam = SimulatedCamera(seed=seed)
    built = build_scene(cam.render(truth), _hulls())
    perceived = built.scene
    if not perceived.objects or (match_objects(perceived, truth) < 0).any():
        return None
    tgt = truth.objects[0].pose.p
    try:
        qs, q = [], Q_HOME
        for w in _push_waypoints(float(tgt[0]), float(tgt[1])):
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, w
            q = robot.ik(T, seeds=[q])
            qs.append(q)
    except CascoError:
        return None
    sim = SimulatedBackend(truth)
    truth_of = tracking_observer(perceived, truth)  # grading only
    tracker = ObjectTracker(perceived, built.segmentation.supports)
    model = MujocoTransitionModel(perceived, np.array(qs), RolloutOptions(), start_arrangement=perceived.arrangement())
    capture = simulated_capture(cam, sim)
    return _TrackingScene(seed - 1, truth, perceived, qs, sim, cam, truth_of, tracker, model, capture)


def _track_push(sc: _TrackingScene, tally: _TrackingTally) -> None:
    """Execute the push edge by edge, observe after each and grade the estimates after every edge that moved
    an object; the scene ends after an edge the arm was stopped on."""
    sim, qs = sc.sim, sc.qs
    sim.move_to(qs[0], 0.5)
    for k, (_u, v) in enumerate(zip(qs[:-1], qs[1:])):
        before = sim.world.get_arrangement(sim.data)
        pred = sc.model.simulate(sc.tracker.last, (k, k + 1))
        fault = None
        try:
            # from the measured joints, as the executor does after a contact held the arm off its vertex
            sim.follow(time_edge(sim.read_joints(), v, 0.5))
        except BackendError as e:
            # the executor's recovery: clear the fault, back off to the edge's start vertex, observe
            # from there with the last tracked arrangement as the prior (this fixed sweep has no
            # other route, so the scene ends after that observation)
            fault = str(e)
            sim.recover()
            sim.follow(time_edge(sim.read_joints(), qs[k], 0.5))
            tally.faults.append(f"scene {sc.index} edge {k}: {fault}")
            pred = Transition(None, failure="blocked")
        after = sim.world.get_arrangement(sim.data)
        moved = before.deviation(after)[0].max() > 0.01
        vis_after = visible_pixels(sc.truth.with_arrangement(after), sc.cam, sim.read_joints())
        t0 = time.perf_counter()
        frames = sc.capture()
        tally.cap_s.append(time.perf_counter() - t0)
        with _Clock() as c:
            obs = sc.tracker.observe(frames, pred.arrangement if pred.ok else None, arm_q=sim.read_joints())
        tally.est_s.append(c.wall)
        tally.est_cpu.append(c.cpu)
        for name, sec in obs.phases.items():
            tally.phases.setdefault(name, []).append(sec)
        tally.edges += 1
        if moved:
            tally.pushes += 1
            _grade_tracking(sc, tally, obs, pred, after, vis_after, k)
        if fault is not None:
            break


def _grade_tracking(
    sc: _TrackingScene,
    tally: _TrackingTally,
    obs: Observation,
    pred: Transition,
    after: Arrangement,
    vis_after: np.ndarray,
    k: int,
) -> None:
    """Grade the observation after edge ``k`` (which moved an object): each perceived object's status against
    what truly happened to it, and the pose errors of the ones still upright and visible."""
    perceived, truth = sc.perceived, sc.truth
    gt = sc.truth_of(sc.sim.world, sc.sim.data)
    dp, _ = obs.arrangement.deviation(gt)
    match = match_objects(perceived, truth)
    for i, obj in enumerate(perceived.objects):
        j = match[i]
        up_true = quat_to_matrix(after.quaternions[j]) @ np.array([0.0, 0.0, 1.0])
        up0 = quat_to_matrix(truth.objects[j].pose.q) @ np.array([0.0, 0.0, 1.0])
        toppled = float(up_true @ up0) < np.cos(np.radians(45.0))
        gone = after.positions[j, 2] < 0.0 or vis_after[j] < HIDDEN_PIXELS
        cls = "gone/hidden" if gone else ("toppled" if toppled else "upright")
        key = (cls, obs.objects[i].status)
        tally.confusion[key] = tally.confusion.get(key, 0) + 1
        if cls != "upright":
            continue
        tally.pos_err.append(float(dp[i]))
        tally.with_pred.append(pred.ok)
        tally.was_tracked.append(obs.objects[i].status == "tracked")
        if dp[i] > 0.02:
            prior_off = (
                float(np.linalg.norm(pred.arrangement.positions[i] - gt.positions[i]))
                if pred.ok and pred.arrangement is not None
                else float("nan")
            )
            # where another object truly is: a swap of look-alikes?
            other = np.linalg.norm(gt.positions - obs.arrangement.positions[i], axis=1)
            other[i] = np.inf
            o_ = int(np.argmin(other))
            tally.worst.append(
                f"scene {sc.index} edge {k}: {obj.name} {obs.objects[i].status} {1e3 * dp[i]:.0f} mm off (prior {1e3 * prior_off:.0f} mm off; {perceived.objects[o_].name} is {1e3 * other[o_]:.0f} mm from it)"
            )
        if len(obj.shapes) == 1 and obj.shapes[0].kind == "cylinder":
            a = quat_to_matrix(obs.arrangement.quaternions[i])[:, 2] @ quat_to_matrix(gt.quaternions[i])[:, 2]
            tally.rot_err.append(float(np.arccos(np.clip(a, -1.0, 1.0))))
        else:
            tally.rot_err.append(float(quat_angle(obs.arrangement.quaternions[i], gt.quaternions[i])))


def _print_tracking(tally: _TrackingTally) -> None:
    """The tracking figures."""
    pe, re = np.array(tally.pos_err), np.degrees(np.array(tally.rot_err))
    print(
        f"tracking: {tally.scenes} tabletop instances, {tally.edges} executed edges, {tally.pushes} of them pushed an object (> 1 cm); errors of every object still upright and visible after those:"
    )
    print(
        f"  position error: median {1e3 * np.median(pe):.2f} mm, p95 {1e3 * np.percentile(pe, 95):.2f} mm, max {1e3 * pe.max():.2f} mm (n={len(pe)})"
    )
    print(
        f"  rotation error: median {np.median(re):.2f} deg, p95 {np.percentile(re, 95):.2f} deg, max {re.max():.2f} deg"
    )
    tr = np.array(tally.was_tracked)
    if tr.any():
        print(
            f"  of those the tracker reported tracked (n={int(tr.sum())}; the other {int((~tr).sum())} it reported lost, keeping the prior): position median {1e3 * np.median(pe[tr]):.2f} mm, p95 {1e3 * np.percentile(pe[tr], 95):.2f} mm, max {1e3 * pe[tr].max():.2f} mm; rotation median {np.median(re[tr]):.2f} deg, p95 {np.percentile(re[tr], 95):.2f} deg, max {re[tr].max():.2f} deg"
        )
    wp = np.array(tally.with_pred)
    if wp.any():
        print(
            f"  where the planner's prediction existed (as in execution, n={int(wp.sum())}): position median {1e3 * np.median(pe[wp]):.2f} mm, max {1e3 * pe[wp].max():.2f} mm; rotation median {np.median(re[wp]):.2f} deg, max {re[wp].max():.2f} deg"
        )
    if (~wp).any():
        print(
            f"  where its rollout failed (prior: the last tracked pose, n={int((~wp).sum())}): position median {1e3 * np.median(pe[~wp]):.2f} mm, max {1e3 * pe[~wp].max():.2f} mm"
        )
    print(
        f"  per observation: estimate wall {_ms(tally.est_s)}; cpu median {1e3 * statistics.median(tally.est_cpu):.1f} ms, max {1e3 * max(tally.est_cpu):.1f} ms; capture (simulated render) wall {_ms(tally.cap_s)}"
    )
    print(
        "  estimate wall per step (points incl. arm mask, register, lost-object search, status/appeared): "
        + ", ".join(
            f"{k} median {1e3 * statistics.median(v):.1f} / max {1e3 * max(v):.1f} ms" for k, v in tally.phases.items()
        )
    )
    if tally.worst:
        print("  upright objects off by more than 2 cm: " + "; ".join(tally.worst))
    print(
        f"  edges ending in a fault (tracking-error limit: the arm blocked), recovered and backed off: {len(tally.faults)}"
        + "".join(f"\n    {f}" for f in tally.faults)
    )
    print(
        "  truth after a push -> tracker status: "
        + ", ".join(f"{a} -> {b}: {n}" for (a, b), n in sorted(tally.confusion.items()))
    )
