"""Accuracy benchmark of hand-eye calibration on synthetic rendered views, per set-up and method.

Prints, for every set-up x method x (closed-form | refined), the mean and worst camera
transform error over several random scenes. Run: python -m calibration.bench [--seeds N].
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

from calibration.calibrate import calibrate_views
from calibration.handeye import METHODS, SETUPS, HandEyeOptions
from calibration.synthetic import RenderOptions, SyntheticRig, synthetic_views
from calibration.transforms import rotation_angle_deg


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bench_calibration", description=__doc__)
    p.add_argument("--seeds", type=int, default=5, help="random scenes per set-up")
    p.add_argument("--views", type=int, default=18, help="board views per scene")
    p.add_argument("--garbage", type=int, default=3, help="noise frames mixed into each scene")
    p.add_argument("--noise", type=float, default=3.0, help="pixel noise sigma (grey levels)")
    p.add_argument("--blur", type=float, default=0.8, help="blur sigma (pixels)")
    p.add_argument("--occlusion", type=float, default=0.06, help="occluded fraction of board area in occluded views")
    p.add_argument(
        "--flange-noise-mm", type=float, default=0.0, help="std. dev. of flange pose position error (FK error)"
    )
    p.add_argument(
        "--flange-noise-deg", type=float, default=0.0, help="std. dev. of flange pose rotation error per axis"
    )
    args = p.parse_args(argv)
    flange_noise = (args.flange_noise_mm / 1000.0, np.radians(args.flange_noise_deg))
    render = RenderOptions(noise_sigma=args.noise, blur_sigma=args.blur, occlusion=args.occlusion)
    print(
        f"{args.seeds} scenes x {args.views} views (+{args.garbage} garbage), noise {args.noise}, blur {args.blur}, "
        f"occlusion {args.occlusion}, flange noise {args.flange_noise_mm} mm / {args.flange_noise_deg} deg; error of the camera transform vs truth"
    )
    print(
        f"{'setup':<12} {'method':<11} {'solve':<11} {'pos mean mm':>11} {'pos max mm':>10} "
        f"{'rot mean deg':>12} {'rot max deg':>11} {'ms/solve':>9}"
    )
    for k, setup in enumerate(SETUPS):
        rig = SyntheticRig.default(setup)
        scenes = []
        t_detect = time.perf_counter()
        for seed in range(args.seeds):
            views = synthetic_views(
                rig,
                args.views,
                np.random.default_rng(1000 * (k + 1) + seed),
                n_garbage=args.garbage,
                render=render,
                flange_noise=flange_noise,
            )
            scenes.append(calibrate_views(views, setup, board=rig.spec, intrinsics=rig.intrinsics))
        t_detect = (time.perf_counter() - t_detect) / args.seeds
        for method in METHODS:
            for refine in (False, True):
                pos, rot, dt = [], [], 0.0
                for scene in scenes:
                    t0 = time.perf_counter()
                    res = scene.resolve(HandEyeOptions(method=method, refine=refine))
                    dt += time.perf_counter() - t0
                    X = res.T_camera
                    pos.append(np.linalg.norm(X[:3, 3] - rig.T_camera[:3, 3]) * 1000)
                    rot.append(rotation_angle_deg(X[:3, :3], rig.T_camera[:3, :3]))
                print(
                    f"{setup:<12} {method:<11} {'refined' if refine else 'closed-form':<11} {np.mean(pos):11.3f} "
                    f"{np.max(pos):10.3f} {np.mean(rot):12.4f} {np.max(rot):11.4f} {1000 * dt / len(scenes):9.1f}"
                )
        print(f"{setup}: render + detect + default solve {t_detect:.2f} s per scene")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
