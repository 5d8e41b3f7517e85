"""Perception benchmark: simulated-camera render time, segmentation time for a 640x480 frame,
scene-build time (10 objects, cold and warm), CoACD cold vs cached, and accuracy over seeded
tabletop scenes.

    python -m experiments.bench_perception [--scenes 20] [--objects 10] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _bracket(name: str, x: float, y: float, yaw: float):
    from casco_robot.geometry import yaw_quat
    from casco_robot.scene import MovableObject, Pose, Shape

    return MovableObject(
        name,
        "bracket",
        [Shape.box((0.07, 0.012, 0.03), Pose.of((0.0, -0.058, 0.0))), Shape.box((0.012, 0.058, 0.03), Pose.of((0.058, 0.012, 0.0)))],
        Pose.of((x, y, 0.03), yaw_quat(yaw)),
        0.3,
    )


def _ms(ts: list[float]) -> str:
    return f"median {1e3 * statistics.median(ts):7.1f} ms  (min {1e3 * min(ts):.1f}, max {1e3 * max(ts):.1f}, n={len(ts)})"


class _Clock:
    """Wall and process CPU time of a block (CPU time is what the code costs on a busy machine)."""

    def __enter__(self):
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc):
        self.wall, self.cpu = time.perf_counter() - self.w, time.process_time() - self.c


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_perception", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenes", type=int, default=20, help="seeded tabletop scenes for the accuracy summary")
    p.add_argument("--objects", type=int, default=10)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)

    from casco_robot.scene import Scene
    from experiments.scenarios import TABLE_TOP_Z, tabletop
    from perception.decomposition import DecompositionOptions
    from perception.evaluation import evaluate
    from perception.reconstruction import ReconstructionOptions
    from perception.scene_builder import SceneBuildOptions, build_scene
    from perception.segmentation import segment_frames
    from perception.simcamera import SimulatedCamera

    cam = SimulatedCamera(seed=0)
    K = cam.intrinsics
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"camera {K.width}x{K.height}, eye {cam.T_base_camera[:3, 3].round(3).tolist()}, noise on; {os.cpu_count()} CPUs, load average {load:.1f}")
    scene = tabletop(0, a.objects, gap=0.03)
    hulls = SceneBuildOptions(progress=False, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(enabled=False)))

    t = time.perf_counter()
    frame = cam.render(scene)
    first_render = time.perf_counter() - t
    renders = []
    for _ in range(a.repeats):
        t = time.perf_counter()
        cam.render(scene)
        renders.append(time.perf_counter() - t)
    print(f"render (simulated camera, {a.objects} objects + table): first {1e3 * first_render:.1f} ms; {_ms(renders)}")

    t = time.perf_counter()
    build_scene(frame, hulls)
    cold = time.perf_counter() - t
    segs, builds, segs_cpu, builds_cpu = [], [], [], []
    for _ in range(a.repeats):
        with _Clock() as c:
            segment_frames(frame, hulls.segmentation)
        segs.append(c.wall)
        segs_cpu.append(c.cpu)
        with _Clock() as c:
            r = build_scene(frame, hulls)
        builds.append(c.wall)
        builds_cpu.append(c.cpu)
    print(f"segmentation (640x480 frame): wall {_ms(segs)}; cpu median {1e3 * statistics.median(segs_cpu):.1f} ms")
    print(f"scene build, {len(r.scene.objects)} objects, hulls/primitives: cold (first call in process) {1e3 * cold:.1f} ms; warm wall {_ms(builds)}; cpu median {1e3 * statistics.median(builds_cpu):.1f} ms")

    # non-convex objects: CoACD in a subprocess, cold cache vs warm cache
    # 7 tabletop objects beyond x = 0.53 and 3 L-shaped brackets in a row in front of the robot
    mixed_objects = [o for o in tabletop(3, 12, gap=0.03).objects if o.pose.p[0] > 0.53][:7]
    mixed_objects += [_bracket("bracket_a", 0.40, -0.19, 0.3), _bracket("bracket_b", 0.40, 0.19, -0.8), _bracket("bracket_c", 0.40, 0.0, 2.0)]
    mixed = Scene("mixed", scene.statics, mixed_objects, scene.q_start, scene.goal)
    mframe = cam.render(mixed)
    with tempfile.TemporaryDirectory() as d:
        opts = SceneBuildOptions(progress=True, reconstruction=ReconstructionOptions(decomposition=DecompositionOptions(cache_dir=Path(d))))
        t = time.perf_counter()
        rc = build_scene(mframe, opts)
        cold_c = time.perf_counter() - t
        opts.progress = False
        warm_c, warm_cpu = [], []
        for _ in range(a.repeats):
            with _Clock() as c:
                rw = build_scene(mframe, opts)
            warm_c.append(c.wall)
            warm_cpu.append(c.cpu)
    kinds = [o.kind for o in rc.objects]
    print(f"scene build, {len(rc.scene.objects)} objects ({kinds.count('decomposed')} decomposed by CoACD): cold cache {1e3 * cold_c:.1f} ms; warm cache wall {_ms(warm_c)}; cpu median {1e3 * statistics.median(warm_cpu):.1f} ms")
    assert [o.kind for o in rw.objects] == kinds

    errs, vols, heights, exact, per_scene = [], [], [], 0, []
    for seed in range(a.scenes):
        truth = tabletop(seed, a.objects, gap=0.03)
        t = time.perf_counter()
        f = cam.render(truth)
        res = build_scene(f, hulls)
        per_scene.append(time.perf_counter() - t)
        e = evaluate(res, truth, TABLE_TOP_Z)
        exact += e.count_exact
        heights.append(e.support_height_error)
        errs += [o.centroid_error for o in e.objects]
        vols += [o.volume_ratio for o in e.objects]
    errs, vols = np.array(errs), np.array(vols)
    print(f"accuracy over {a.scenes} tabletop scenes x {a.objects} objects (gap 3 cm, one view, noise on):")
    print(f"  object count exact: {exact}/{a.scenes}")
    print(f"  centroid error (completed body center vs true center): median {1e3 * np.median(errs):.2f} mm, p95 {1e3 * np.percentile(errs, 95):.2f} mm, max {1e3 * errs.max():.2f} mm")
    print(f"  support plane height error: max {1e3 * max(heights):.2f} mm")
    print(f"  volume ratio (reconstructed / true): min {vols.min():.3f}, median {np.median(vols):.3f}, max {vols.max():.3f}")
    print(f"  render + build per scene: {_ms(per_scene)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
