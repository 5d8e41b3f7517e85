"""What the perception benchmarks (``bench_perception``, ``bench_tracking``) measure with: a timing
clock (wall and CPU), the hull-only build options, and each true object's visible pixels in a
noise-free render.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from casco_robot.scene import Scene
from perception.decomposition import DecompositionOptions
from perception.frames import Frame
from perception.reconstruction import ReconstructionOptions
from perception.scene_builder import SceneBuildOptions
from perception.simcamera import DepthNoise, SimulatedCamera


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
