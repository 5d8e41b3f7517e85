"""Point clouds in the robot base frame: back-projection of frames, workspace crop, voxel down-sampling.

Every point remembers the frame and pixel it came from, so segments map back to image masks
(for ground-truth labels and color crops).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from perception.frames import Frame, FrameError


@dataclass
class PointCloud:
    """Points (N, 3) in the base frame with their RGB colors (N, 3) uint8, source frame index and flat pixel index."""

    points: np.ndarray
    colors: np.ndarray
    frame_index: np.ndarray
    pixel: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def select(self, mask_or_index: np.ndarray) -> PointCloud:
        return PointCloud(
            self.points[mask_or_index],
            self.colors[mask_or_index],
            self.frame_index[mask_or_index],
            self.pixel[mask_or_index],
        )


def backproject(frame: Frame, frame_index: int = 0) -> PointCloud:
    """All valid depth pixels of ``frame`` as base-frame points. Raises FrameError if no pixel has depth."""
    valid = frame.valid_depth()
    if not valid.any():
        n_nan = int(np.isnan(frame.depth).sum())
        what = (
            "all depth values are NaN"
            if n_nan == frame.depth.size
            else "no pixel has a finite positive depth (empty depth image?)"
        )
        raise FrameError(
            f"frame at t={frame.timestamp}: {what}; check that the depth stream is running and the camera sees the scene"
        )
    K = frame.intrinsics
    pix = np.flatnonzero(valid)
    v, u = np.divmod(pix, K.width)
    z = frame.depth.ravel()[pix].astype(np.float64)
    pc = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
    T = frame.T_base_camera
    pts = pc @ T[:3, :3].T + T[:3, 3]
    colors = frame.color.reshape(-1, 3)[pix]
    return PointCloud(pts, colors, np.full(len(pix), frame_index, dtype=np.int32), pix.astype(np.int64))


def merge(clouds: list[PointCloud]) -> PointCloud:
    """Concatenate clouds (e.g. of several calibrated cameras)."""
    return PointCloud(
        np.concatenate([c.points for c in clouds]),
        np.concatenate([c.colors for c in clouds]),
        np.concatenate([c.frame_index for c in clouds]),
        np.concatenate([c.pixel for c in clouds]),
    )


def crop_mask(points: np.ndarray, lower: npt.ArrayLike, upper: npt.ArrayLike) -> np.ndarray:
    """Points inside the axis-aligned box [lower, upper] (the workspace crop)."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    return np.all((points >= lo) & (points <= hi), axis=1)


def voxel_downsample(points: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-grid centroids and, for every input point, the index of its voxel (so labels map back)."""
    if voxel <= 0:
        raise ValueError(f"voxel size must be > 0, got {voxel}")
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    return sums / counts[:, None], inverse
