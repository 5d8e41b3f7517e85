"""At rest before observing, on a camera: the robot section's settle rule measured in depth frames.

The rollouts, and the simulated robot before it observes, wait after an edge until every object
is at rest (casco_robot.robot_settings). On the real robot the objects' speeds are not known; the
camera tells motion instead: the scene is still when ``FrameSettle.frames`` consecutive frames each
differ from the one before by less than ``FrameSettle.motion`` (m) of depth (``settle_frame_motion``,
``settle_frames``), and the wait gives up after ``FrameSettle.cap`` seconds (``settle_cap``), when the
observation is made anyway and the report says the scene was not still.

How two frames differ (``frame_motion``): the image is cut into square tiles (``tile`` pixels); in
each tile, over the pixels with a depth in both frames, the median absolute depth change; the
largest of those medians. The median makes one tile robust to the sensor's per-pixel noise and to
flickering edge pixels; taking the largest tile (not one median over the whole image) lets a
rocking cup that covers 1 % of the image count, where the still table around it would otherwise
decide. A tile with fewer than ``min_valid`` of its pixels valid in both frames is skipped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from casco_robot.errors import ConfigError
from perception.frames import Frame


@dataclass(frozen=True)
class FrameSettle:
    """The settle rule on a camera: ``frames`` consecutive frames whose depth changed by less than
    ``motion`` (m, ``frame_motion``) from the frame before, waited for at most ``cap`` seconds."""

    motion: float = 0.002
    frames: int = 3
    cap: float = 20.0
    tile: int = 16
    min_valid: float = 0.25

    def __post_init__(self) -> None:
        if not (self.motion > 0 and math.isfinite(self.motion)):
            raise ConfigError(f"FrameSettle.motion must be a depth change > 0 m, got {self.motion!r}")
        if isinstance(self.frames, bool) or not isinstance(self.frames, int) or self.frames < 2:
            raise ConfigError(f"FrameSettle.frames must be an integer >= 2, got {self.frames!r}")
        if not self.cap > 0:
            raise ConfigError(f"FrameSettle.cap must be > 0 s, got {self.cap!r}")
        if self.tile < 1 or not 0 < self.min_valid <= 1:
            raise ConfigError(f"FrameSettle: tile >= 1 px and min_valid in (0, 1], got {self.tile}, {self.min_valid}")


@dataclass
class SettleReport:
    """One wait: ``still`` (False: the cap was reached), frames read, seconds waited, and the depth
    change (m) between the last two frames (nan after one frame)."""

    still: bool
    frames: int
    seconds: float
    motion: float


def frame_motion(a: np.ndarray, b: np.ndarray, tile: int = 16, min_valid: float = 0.25) -> float:
    """How much depth image ``b`` differs from ``a`` (m; module docstring): the largest, over the image's
    tiles, of the median absolute depth change over the pixels valid (> 0) in both; 0 when no tile has
    enough valid pixels."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"depth images of shapes {a.shape} and {b.shape}")
    d = np.where((a > 0) & (b > 0), np.abs(a - b), np.nan)
    H, W = d.shape
    nh, nw = -(-H // tile), -(-W // tile)
    padded = np.full((nh * tile, nw * tile), np.nan)
    padded[:H, :W] = d
    tiles = padded.reshape(nh, tile, nw, tile).transpose(0, 2, 1, 3).reshape(nh * nw, tile * tile)
    valid = np.count_nonzero(~np.isnan(tiles), axis=1)
    enough = valid >= max(1, math.ceil(min_valid * tile * tile))
    if not enough.any():
        return 0.0
    return float(np.nanmedian(tiles[enough], axis=1).max())


def _frames_motion(a: Sequence[Frame], b: Sequence[Frame], rule: FrameSettle) -> float:
    """The largest ``frame_motion`` between the same views of two captures."""
    return max((frame_motion(fa.depth, fb.depth, rule.tile, rule.min_valid) for fa, fb in zip(a, b)), default=0.0)


def wait_until_still(
    capture: Callable[[], list[Frame]], rule: FrameSettle, now: Callable[[], float] = time.monotonic
) -> tuple[list[Frame], SettleReport]:
    """Capture until the scene is still by ``rule`` or its cap has passed: the last capture (observed
    next) and what the wait found. ``now``: the clock the cap is measured on."""
    t0 = now()
    frames = capture()
    n, run, motion = 1, 1, math.nan  # run: consecutive frames, this one included, each still from the one before
    while run < rule.frames:
        if now() - t0 >= rule.cap:
            return frames, SettleReport(False, n, now() - t0, motion)
        nxt = capture()
        n += 1
        motion = _frames_motion(frames, nxt, rule)
        run = run + 1 if motion < rule.motion else 1
        frames = nxt
    return frames, SettleReport(True, n, now() - t0, motion)
