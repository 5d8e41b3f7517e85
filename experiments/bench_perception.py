"""Perception benchmark: simulated-camera render time, segmentation time for a 640x480 frame,
scene-build time (10 objects, cold and warm), CoACD cold vs cached, and accuracy over seeded
tabletop scenes; packed clutter (the benchmark's tabletop instances and a 5 mm-gap family);
valid depth vs random dropout; camera tracking over executed pushes.

    python -m experiments.bench_perception [--scenes 20] [--objects 10] [--repeats 5]
    python -m experiments.bench_perception --only packed [--scenes 20] [--first 0] [--views 1] [--family mesh]
    python -m experiments.bench_perception --only dropout
    python -m experiments.bench_perception --only coacd [--scenes 20]
    python -m experiments.bench_perception --only tracking [--push-edges 20]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.geometry import quat_angle, quat_to_matrix, yaw_quat
from casco_robot.household import household_instance, parts_volume
from casco_robot.robot import Q_HOME, Robot, default_robot
from casco_robot.scenarios import TABLE_TOP_Z, tabletop, tabletop_instance
from casco_robot.scene import Arrangement, MovableObject, Pose, Scene, Shape
from casco_robot.timing import time_edge
from execution.backend import BackendError
from execution.sim_backend import SimulatedBackend
from perception.decomposition import DecompositionOptions
from perception.evaluation import evaluate, match_objects, tracking_observer
from perception.frames import Frame
from perception.quality import valid_depth_share
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, SceneBuildResult, build_scene
from perception.segmentation import SupportPlaneError, segment_frames
from perception.simcamera import DepthNoise, SimulatedCamera, look_at
from perception.tracking import ObjectTracker, Observation, simulated_capture
from planning.rollout import MujocoTransitionModel, RolloutOptions
from planning.transition import Transition


def _bracket(name: str, x: float, y: float, yaw: float) -> MovableObject:
    return MovableObject(
        name,
        "bracket",
        [
            Shape.box((0.07, 0.012, 0.03), Pose.of((0.0, -0.058, 0.0))),
            Shape.box((0.012, 0.058, 0.03), Pose.of((0.058, 0.012, 0.0))),
        ],
        Pose.of((x, y, 0.03), yaw_quat(yaw)),
        0.3,
    )


def _ms(ts: list[float]) -> str:
    return (
        f"median {1e3 * statistics.median(ts):7.1f} ms  (min {1e3 * min(ts):.1f}, max {1e3 * max(ts):.1f}, n={len(ts)})"
    )


class _Clock:
    """Wall and process CPU time of a block (CPU time is what the code costs on a busy machine)."""

    wall: float
    cpu: float

    def __enter__(self) -> _Clock:
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall, self.cpu = time.perf_counter() - self.w, time.process_time() - self.c


def _hulls() -> SceneBuildOptions:
    return SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
    )


HIDDEN_PIXELS = 300  # fewer visible pixels: too little in view to judge a pose (voxels per pixel: docs/perception.md#packed-clutter)


def _instance_ids(frame: Frame) -> np.ndarray:
    """The per-pixel object indices of a simulated camera's frame (it labels every pixel)."""
    ids = frame.instance_ids
    assert ids is not None, "a simulated camera's frame has instance ids"
    return ids


def visible_pixels(truth: Scene, camera: SimulatedCamera, arm_q: np.ndarray | None = None) -> np.ndarray:
    """Pixels of each true object in a noise-free render from ``camera``'s pose (the arm at ``arm_q`` in front, if given)."""
    f = SimulatedCamera(camera.intrinsics, camera.T_base_camera, DepthNoise(enabled=False)).render(truth, arm_q=arm_q)
    ids = _instance_ids(f)
    return np.bincount(ids[ids >= 0].ravel(), minlength=len(truth.objects))


# The packed figures are also given over objects with at least this many visible pixels (noise-free
# render): fewer make fewer voxels than ``min_cluster_voxels``, a cluster the segmentation discards
# as noise, so no single view perceives such an object (see docs/perception.md#packed-clutter)
PERCEIVABLE_PIXELS = 50

VISIBLE_SHARE = 0.3  # the packed-clutter figures are also given over objects with at least this much of their projected area visible


def visible_share(truth: Scene, camera: SimulatedCamera, vis: np.ndarray) -> np.ndarray:
    """Per true object: visible pixels / pixels it covers when rendered alone on the table (noise-free)."""
    cam = SimulatedCamera(camera.intrinsics, camera.T_base_camera, DepthNoise(enabled=False))
    alone = np.array(
        [
            max(int((_instance_ids(cam.render(dataclasses.replace(truth, objects=[o]))) == 0).sum()), 1)
            for o in truth.objects
        ]
    )
    return vis / alone


def one_to_one(result: SceneBuildResult, truth: Scene, frame: Frame) -> tuple[int, list[float | None], list[str]]:
    """True objects found one-to-one: exactly one segment whose pixels are mostly (> 90 %) this
    object and no other segment mostly it. Returns (count, per true object its centroid error or
    None when not found one-to-one, what went wrong)."""
    owners: dict[int, list] = {}
    for seg, obj in zip(result.segments, result.scene.objects):
        if seg.instance is not None and seg.label_purity > 0.9:
            owners.setdefault(seg.instance, []).append(obj)
    merged = {seg.instance for seg in result.segments if seg.instance is not None and seg.label_purity <= 0.9}
    n = 0
    errs: list[float | None] = []
    notes: list[str] = []
    for i, t in enumerate(truth.objects):
        found = owners.get(i, [])
        if len(found) == 1:
            n += 1
            err = float(np.linalg.norm(found[0].pose.p - t.pose.p))
            errs.append(err)
            if err > 0.01:
                notes.append(f"{t.name} found, centroid {1e3 * err:.0f} mm off")
        else:
            errs.append(None)
            why = "split" if len(found) > 1 else ("merged" if i in merged else "missed")
            notes.append(f"{t.name} {why}")
    return n, errs, notes


SIDE_EYE = (0.6, -0.9, 0.9)  # the second view of ``packed --views 2``: from the robot's right, same target


def _kind_of(truth_name: str) -> str:
    """The kind of a household object from its name (``lying_food_can_9`` -> ``lying food can``)."""
    return truth_name.rsplit("_", 1)[0].replace("_", " ")


def packed(n_scenes: int, views: int = 1, first: int = 0, family: str = "generated") -> None:
    """Packed clutter, noise on: benchmark tabletop instances and 5 mm-gap scenes of 10 objects,
    one view (or, ``views`` 2, fused with a side view; visibility is counted in the first view).
    Scenes are seeds ``first`` .. ``first + n_scenes - 1`` of each family (``--first 20``: a
    held-out set for parameters chosen on seeds 0-19).

    Besides the full figure, the figure over objects with at least ``VISIBLE_SHARE`` of their
    projected area visible (visible pixels / pixels when rendered alone): one view cannot place an
    object of which it sees a sliver, whatever the method. ``family`` "mesh": the household family
    of mesh objects (``casco_robot.household``) instead, with per-kind volume and mass ratios."""
    cam = SimulatedCamera(seed=0)
    side = SimulatedCamera(T_base_camera=look_at(SIDE_EYE, (0.6, 0.0, 0.0)), seed=1)
    opts = _hulls()
    families: tuple[tuple[str, Callable[[int], Scene]], ...] = (
        ("tabletop instances (0.5-1.5 cm gaps)", tabletop_instance),
        ("tabletop, 10 objects, 5 mm gaps", lambda s: tabletop(s, 10, gap=0.005)),
    )
    if family == "mesh":
        families = (("household meshes (0.5-2 cm gaps)", household_instance),)
    for name, make in families:
        per_kind: dict[str, list[tuple[float, float, float]]] = {}
        found = total = exact = n_vis = found_vis = n_px = found_px = 0
        min_found_px = None
        errs, errs_vis, walls, cpus, notes = [], [], [], [], []
        for seed in range(first, first + n_scenes):
            truth = make(seed)
            vis = visible_pixels(truth, cam)
            share = visible_share(truth, cam, vis)
            f = cam.render(truth)
            frames = [f, side.render(truth)] if views == 2 else f
            build_scene(frames, opts)  # warm
            with _Clock() as c:
                r = build_scene(frames, opts)
            walls.append(c.wall)
            cpus.append(c.cpu)
            k, per_obj, why = one_to_one(r, truth, f)
            if family == "mesh":
                _tally_kinds(r, truth, per_obj, per_kind)
            found += k
            total += len(truth.objects)
            exact += k == len(truth.objects) and len(r.scene.objects) == len(truth.objects)
            for i, e in enumerate(per_obj):
                if e is not None:
                    errs.append(e)
                    min_found_px = int(vis[i]) if min_found_px is None else min(min_found_px, int(vis[i]))
                if vis[i] >= PERCEIVABLE_PIXELS:
                    n_px += 1
                    found_px += e is not None
                if share[i] >= VISIBLE_SHARE:
                    n_vis += 1
                    if e is not None:
                        found_vis += 1
                        errs_vis.append(e)
            notes += [
                f"seed {seed}: {w} ({vis[truth.object_index(w.split()[0])]} px, "
                f"{share[truth.object_index(w.split()[0])]:.0%} visible)"
                for w in why
            ]
        ea, ev = np.array(errs), np.array(errs_vis)
        print(
            f"packed clutter, {name}, {n_scenes} scenes (seeds {first}-{first + n_scenes - 1}), {'one view' if views == 1 else 'two views fused'}, noise on:"
        )
        print(
            f"  objects found one-to-one: {found}/{total} ({100 * found / total:.1f} %); scenes exact {exact}/{n_scenes}"
        )
        print(
            f"  of objects with >= {PERCEIVABLE_PIXELS} visible pixels: found {found_px}/{n_px} ({100 * found_px / max(n_px, 1):.1f} %); the fewest visible pixels of an object found: {min_found_px}"
        )
        print(
            f"  centroid error of the objects found: median {1e3 * np.median(ea):.2f} mm, p95 {1e3 * np.percentile(ea, 95):.2f} mm, max {1e3 * ea.max():.2f} mm"
        )
        print(
            f"  objects with >= {VISIBLE_SHARE:.0%} of their projected area visible: found {found_vis}/{n_vis} ({100 * found_vis / max(n_vis, 1):.1f} %); centroid error median {1e3 * np.median(ev):.2f} mm, p95 {1e3 * np.percentile(ev, 95):.2f} mm, max {1e3 * ev.max():.2f} mm"
        )
        print(
            f"  scene build per frame (warm): wall {_ms(walls)}; cpu median {1e3 * statistics.median(cpus):.1f} ms, max {1e3 * max(cpus):.1f} ms"
        )
        for kind_name, rows in sorted(per_kind.items()):
            a = np.array(rows)
            print(
                f"  {kind_name:18s} n={len(a):3d}  centroid median {1e3 * np.median(a[:, 0]):5.1f} mm, max {1e3 * a[:, 0].max():5.1f} mm; "
                f"volume ratio median {np.median(a[:, 1]):.2f} ({a[:, 1].min():.2f}-{a[:, 1].max():.2f}); "
                f"mass ratio median {np.median(a[:, 2]):.2f} ({a[:, 2].min():.2f}-{a[:, 2].max():.2f})"
            )
        if notes:
            print("  not one-to-one, or off by more than 10 mm: " + "; ".join(notes))


def _tally_kinds(
    r: SceneBuildResult,
    truth: Scene,
    per_obj: list[float | None],
    per_kind: dict[str, list[tuple[float, float, float]]],
) -> None:
    """Per kind of household object found one-to-one: centroid error, volume and mass ratios (perceived / true)."""
    best: dict[int, tuple[MovableObject, float]] = {}
    for seg, obj, rec in zip(r.segments, r.scene.objects, r.objects):
        if seg.instance is not None and seg.label_purity > 0.9:
            best[seg.instance] = (obj, rec.volume)
    for i, e in enumerate(per_obj):
        if e is None or i not in best:
            continue
        t = truth.objects[i]
        obj, vol = best[i]
        per_kind.setdefault(_kind_of(t.name), []).append((e, vol / parts_volume(t.shapes), obj.mass / t.mass))


COACD_SETTINGS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("default", {}),
    ("threshold 0.05", {"threshold": 0.05}),
    ("threshold 0.12", {"threshold": 0.12}),
    ("threshold 0.05, 10 hulls", {"threshold": 0.05, "max_convex_hull": 10}),
    ("4 hulls", {"max_convex_hull": 4}),
    ("resolution 2000", {"resolution": 2000}),
)


def coacd_settings(n_scenes: int, first: int = 0) -> None:
    """CoACD parameters measured on the bodies the household family's non-convex footprints give
    (the occupied footprint extruded to the top, as the reconstruction hands it to CoACD): per
    setting the parts' summed volume over the body's (growth), their number, and the wall time of
    the subprocess (no cache)."""
    import trimesh

    from perception.decomposition import CoacdParams, convex_parts
    from perception.reconstruction import footprint_prism, plane_frame, reconstruct_segment

    cam = SimulatedCamera(seed=0)
    opts = _hulls()
    bodies: list[tuple[str, np.ndarray, np.ndarray]] = []
    kinds: list[str] = []
    for seed in range(first, first + n_scenes):
        truth = household_instance(seed)
        seg = segment_frames(cam.render(truth), opts.segmentation)
        for sg in seg.segments:
            sup = seg.supports[sg.support]
            rec = reconstruct_segment(sg, sup, options=opts.reconstruction)
            kinds.append(rec.kind)
            if rec.kind != "hull-fallback":
                continue
            T0 = plane_frame(sup, sg.points.mean(axis=0)[:2])
            local = (sg.points - T0[:3, 3]) @ T0[:3, :3]
            uv = local[:, :2] - (rec.pose.p - T0[:3, 3]) @ T0[:3, :2]
            col = footprint_prism(uv, opts.reconstruction.grid, rec.height)
            if col is not None:
                name = truth.objects[sg.instance].name if sg.instance is not None else "?"
                bodies.append((f"seed {seed} {name}", col[0], col[1]))
    print(
        f"CoACD settings on the {len(bodies)} non-convex household bodies of seeds {first}-{first + n_scenes - 1} "
        f"(kinds of the {len(kinds)} completed bodies: "
        + ", ".join(f"{k} {kinds.count(k)}" for k in sorted(set(kinds)))
        + "):"
    )
    if not bodies:
        return
    for label, change in COACD_SETTINGS:
        params = dataclasses.replace(CoacdParams(), **change)
        growth, parts, secs = [], [], []
        for _name, v, f in bodies:
            t = time.perf_counter()
            out, info = convex_parts(v, f, DecompositionOptions(cache_dir=None, params=params))
            secs.append(time.perf_counter() - t)
            vol = float(trimesh.Trimesh(v, f, process=False).volume)
            growth.append(sum(float(trimesh.Trimesh(pv, pf).convex_hull.volume) for pv, pf in out) / vol)
            parts.append(len(out) if info.source == "coacd" else 0)
        g = np.array(growth)
        print(
            f"  {label:26s} volume growth median {np.median(g):.3f}, max {g.max():.3f}; parts median "
            f"{statistics.median(parts)}, max {max(parts)}; time median {statistics.median(secs):.2f} s, max {max(secs):.2f} s"
        )


def dropout(n_scenes: int = 5) -> None:
    """Valid depth share over the table and objects found vs uniformly random depth dropout."""
    opts = _hulls()
    print(f"random depth dropout, {n_scenes} tabletop instances, one view:")
    for p in (0.002, 0.1, 0.3, 0.5, 0.7, 0.9, 0.95, 0.98):
        shares, found, total = [], 0, 0
        for seed in range(n_scenes):
            truth = tabletop_instance(seed)
            f = SimulatedCamera(seed=seed, noise=DepthNoise(random_dropout=p)).render(truth)
            total += len(truth.objects)
            try:
                r = build_scene(f, opts)
            except SupportPlaneError:
                continue
            shares.append(valid_depth_share(f, r.segmentation.supports)[0])
            found += one_to_one(r, truth, f)[0]
        print(
            f"  dropout {p:5.3f}: valid depth over the table {np.mean(shares) if shares else float('nan'):6.1%}; objects found one-to-one {found}/{total}"
        )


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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_perception", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=20, help="seeded tabletop scenes for the accuracy summary")
    p.add_argument("--objects", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--only", choices=("speed", "packed", "dropout", "tracking", "coacd"), help="run one part (default: all)"
    )
    p.add_argument("--push-edges", type=int, default=20, help="tracking: executed edges that push objects")
    p.add_argument("--views", type=int, choices=(1, 2), default=1, help="packed: one view, or fused with a side view")
    p.add_argument("--first", type=int, default=0, help="packed: first scene seed (20: the held-out seeds 20-39)")
    p.add_argument(
        "--family",
        choices=("generated", "mesh"),
        default="generated",
        help="packed: the generated box/cylinder families, or the household family of mesh objects",
    )
    a = p.parse_args(argv)
    if a.only == "packed":
        packed(a.scenes, a.views, a.first, a.family)
        return 0
    if a.only == "dropout":
        dropout()
        return 0
    if a.only == "coacd":
        coacd_settings(a.scenes, a.first)
        return 0
    if a.only == "tracking":
        tracking(a.push_edges)
        return 0

    cam = SimulatedCamera(seed=0)
    K = cam.intrinsics
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"camera {K.width}x{K.height}, eye {cam.T_base_camera[:3, 3].round(3).tolist()}, noise on; {os.cpu_count()} CPUs, load average {load:.1f}"
    )
    scene = tabletop(0, a.objects, gap=0.03)
    hulls = SceneBuildOptions(
        progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False))
    )

    _build_speed(cam, scene, hulls, a.objects, a.repeats)
    _coacd_speed(cam, scene, a.repeats)
    _accuracy(cam, hulls, a.scenes, a.objects)
    if a.only is None:
        packed(a.scenes)
        dropout()
        tracking(a.push_edges)
    return 0


def _build_speed(cam: SimulatedCamera, scene: Scene, hulls: SceneBuildOptions, n_objects: int, repeats: int) -> None:
    """Render, segmentation and scene-build times (hulls and primitives, no CoACD) of one frame of ``scene``."""
    t = time.perf_counter()
    frame = cam.render(scene)
    first_render = time.perf_counter() - t
    renders = []
    for _ in range(repeats):
        t = time.perf_counter()
        cam.render(scene)
        renders.append(time.perf_counter() - t)
    print(f"render (simulated camera, {n_objects} objects + table): first {1e3 * first_render:.1f} ms; {_ms(renders)}")

    t = time.perf_counter()
    build_scene(frame, hulls)
    cold = time.perf_counter() - t
    segs, builds, segs_cpu, builds_cpu = [], [], [], []
    for _ in range(repeats):
        with _Clock() as c:
            segment_frames(frame, hulls.segmentation)
        segs.append(c.wall)
        segs_cpu.append(c.cpu)
        with _Clock() as c:
            r = build_scene(frame, hulls)
        builds.append(c.wall)
        builds_cpu.append(c.cpu)
    print(f"segmentation (640x480 frame): wall {_ms(segs)}; cpu median {1e3 * statistics.median(segs_cpu):.1f} ms")
    print(
        f"scene build, {len(r.scene.objects)} objects, hulls/primitives: cold (first call in process) {1e3 * cold:.1f} ms; warm wall {_ms(builds)}; cpu median {1e3 * statistics.median(builds_cpu):.1f} ms"
    )


def _coacd_speed(cam: SimulatedCamera, scene: Scene, repeats: int) -> None:
    """Scene build with non-convex objects: CoACD in a subprocess, cold cache vs warm cache."""
    # 7 tabletop objects beyond x = 0.53 and 3 L-shaped brackets in a row in front of the robot
    mixed_objects = [o for o in tabletop(3, 12, gap=0.03).objects if o.pose.p[0] > 0.53][:7]
    mixed_objects += [
        _bracket("bracket_a", 0.40, -0.19, 0.3),
        _bracket("bracket_b", 0.40, 0.19, -0.8),
        _bracket("bracket_c", 0.40, 0.0, 2.0),
    ]
    mixed = Scene("mixed", scene.statics, mixed_objects, scene.q_start, scene.goal)
    mframe = cam.render(mixed)
    with tempfile.TemporaryDirectory() as d:
        opts = SceneBuildOptions(
            progress=True, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(cache_dir=Path(d)))
        )
        t = time.perf_counter()
        rc = build_scene(mframe, opts)
        cold_c = time.perf_counter() - t
        opts.progress = False
        warm_c, warm_cpu = [], []
        for _ in range(repeats):
            with _Clock() as c:
                rw = build_scene(mframe, opts)
            warm_c.append(c.wall)
            warm_cpu.append(c.cpu)
    kinds = [o.kind for o in rc.objects]
    print(
        f"scene build, {len(rc.scene.objects)} objects ({kinds.count('decomposed')} decomposed by CoACD): cold cache {1e3 * cold_c:.1f} ms; warm cache wall {_ms(warm_c)}; cpu median {1e3 * statistics.median(warm_cpu):.1f} ms"
    )
    assert [o.kind for o in rw.objects] == kinds


def _accuracy(cam: SimulatedCamera, hulls: SceneBuildOptions, n_scenes: int, n_objects: int) -> None:
    """Accuracy of the built scenes over seeded tabletop scenes (one view, noise on)."""
    errs, vols, heights, exact, per_scene = [], [], [], 0, []
    for seed in range(n_scenes):
        truth = tabletop(seed, n_objects, gap=0.03)
        t = time.perf_counter()
        f = cam.render(truth)
        res = build_scene(f, hulls)
        per_scene.append(time.perf_counter() - t)
        e = evaluate(res, truth, TABLE_TOP_Z)
        exact += e.count_exact
        heights.append(e.support_height_error)
        errs += [o.centroid_error for o in e.objects]
        vols += [o.volume_ratio for o in e.objects]
    err_a, vol_a = np.array(errs), np.array(vols)
    print(f"accuracy over {n_scenes} tabletop scenes x {n_objects} objects (gap 3 cm, one view, noise on):")
    print(f"  object count exact: {exact}/{n_scenes}")
    print(
        f"  centroid error (completed body center vs true center): median {1e3 * np.median(err_a):.2f} mm, p95 {1e3 * np.percentile(err_a, 95):.2f} mm, max {1e3 * err_a.max():.2f} mm"
    )
    print(f"  support plane height error: max {1e3 * max(heights):.2f} mm")
    print(
        f"  volume ratio (reconstructed / true): min {vol_a.min():.3f}, median {np.median(vol_a):.3f}, max {vol_a.max():.3f}"
    )
    print(f"  render + build per scene: {_ms(per_scene)}")


if __name__ == "__main__":
    raise SystemExit(main())
