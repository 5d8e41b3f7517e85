"""Is a perceived scene trustworthy enough to plan on? Depth coverage of the workspace and the object count.

Two signs of a degraded frame, each with a warning and an error threshold:

- *Valid depth share*: of the pixels whose ray meets a detected support (table top, shelf
  board) inside its footprint, i.e. pixels that look at the table or at something standing on
  it, the share that carries a depth value. Off-table pixels are left out because missing depth
  there (open space, far walls) says nothing about the objects. A clean simulated view keeps
  nearly all of them (the sensor model drops 90 % of the pixels on depth edges); how many objects
  are still found under uniformly random dropout is measured in
  docs/measurements.md#perception-degraded-frame-thresholds.
  Real loss is not uniform: dark, shiny or transparent surfaces go missing whole, so every percent
  below a clean view is a missing piece of some object. Hence a warning below
  ``warn_valid_depth`` = 0.85 (more than ten points below a clean view) and an error below
  ``min_valid_depth`` = 0.30 (where even uniform dropout starts losing objects).
- *Object shortfall*: when the caller knows how many objects to expect (a recording's task
  names it), perceiving fewer than ``warn_object_ratio`` of them is a warning and fewer than
  ``min_object_ratio`` an error: a plan over a scene with missing objects pushes what it
  cannot see.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from casco_robot.errors import CascoError
from perception.footprint import polygon_inside_distance
from perception.frames import Frame
from perception.segments import SupportPlane


class DegradedFrameError(CascoError):
    """The frames are too degraded to plan on (too little valid depth, far too few objects)."""


class DegradedFrameWarning(UserWarning):
    """The frames are degraded; the plan may miss objects."""


@dataclass
class QualityOptions:
    warn_valid_depth: float = 0.85
    min_valid_depth: float = 0.30
    warn_object_ratio: float = 0.75
    min_object_ratio: float = 0.50
    stride: int = 2  # pixel subsampling of the coverage estimate


def valid_depth_share(frame: Frame, supports: list[SupportPlane], stride: int = 2) -> tuple[float, int]:
    """(share of support-region pixels with valid depth, number of support-region pixels sampled)."""
    K = frame.intrinsics
    v, u = np.mgrid[0 : K.height : stride, 0 : K.width : stride]
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1).reshape(-1, 3)
    T = frame.T_base_camera
    dirs = d @ T[:3, :3].T
    o = T[:3, 3]
    looking = np.zeros(len(dirs), dtype=bool)
    for sp in supports:
        denom = dirs @ sp.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -(o @ sp.normal + sp.offset) / denom
        ok = np.isfinite(t) & (t > 0)
        hit = o + np.where(ok, t, 0.0)[:, None] * dirs
        looking |= ok & (polygon_inside_distance(hit[:, :2], sp.hull_xy) >= 0)
    n = int(looking.sum())
    if n == 0:
        return 0.0, 0
    valid = frame.valid_depth()[0 : K.height : stride, 0 : K.width : stride].ravel()
    return float(valid[looking].mean()), n


def check_quality(
    frames: list[Frame],
    supports: list[SupportPlane],
    n_objects: int,
    expected_objects: int | None = None,
    options: QualityOptions | None = None,
) -> list[str]:
    """Warnings (also issued as DegradedFrameWarning) about degraded frames; DegradedFrameError below the error thresholds."""
    o = options or QualityOptions()
    out: list[str] = []
    for k, f in enumerate(frames):
        share, n = valid_depth_share(f, supports, o.stride)
        if n == 0:
            continue
        if share < o.min_valid_depth:
            raise DegradedFrameError(
                f"frame {k}: only {share:.0%} of the pixels looking at the table carry depth (< {o.min_valid_depth:.0%}); objects would be lost, so nothing is planned"
            )
        if share < o.warn_valid_depth:
            out.append(
                f"frame {k}: only {share:.0%} of the pixels looking at the table carry depth (< {o.warn_valid_depth:.0%}); objects may be missing"
            )
    if expected_objects:
        ratio = n_objects / expected_objects
        if ratio < o.min_object_ratio:
            raise DegradedFrameError(
                f"perceived {n_objects} objects where {expected_objects} are expected (< {o.min_object_ratio:.0%}); nothing is planned"
            )
        if ratio < o.warn_object_ratio:
            out.append(
                f"perceived {n_objects} objects where {expected_objects} are expected; the plan may push objects it cannot see"
            )
    for w in out:
        warnings.warn(w, DegradedFrameWarning, stacklevel=2)
    return out
