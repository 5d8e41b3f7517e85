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

from casco_robot.geometry import yaw_quat
from casco_robot.household import household_instance, parts_volume
from casco_robot.scenarios import TABLE_TOP_Z, tabletop, tabletop_instance
from casco_robot.scene import MovableObject, Pose, Scene, Shape
from experiments.perception_probe import _Clock, _hulls, _instance_ids, _ms, visible_pixels
from perception.decomposition import DecompositionOptions
from perception.evaluation import evaluate
from perception.frames import Frame
from perception.quality import valid_depth_share
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions, SceneBuildResult, build_scene
from perception.segmentation import SupportPlaneError, segment_frames
from perception.simcamera import DepthNoise, SimulatedCamera, look_at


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
        from experiments.bench_tracking import tracking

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
        from experiments.bench_tracking import tracking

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
