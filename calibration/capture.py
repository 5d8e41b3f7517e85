"""Capture flow for a real set-up: move through joint configurations, grab a frame at each, calibrate, write."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from calibration.board import CharucoBoardSpec
from calibration.calibrate import CalibrationOptions, CalibrationResult, calibrate_views
from calibration.errors import CalibrationError
from calibration.extrinsics import save_extrinsics
from calibration.intrinsics import Intrinsics
from calibration.views import CapturedView, save_views


@runtime_checkable
class CalibrationBackend(Protocol):
    """What calibration needs from a robot backend (the execution package implements it)."""

    def read_joints(self) -> np.ndarray:
        """Measured joint positions, shape (7,)."""
        ...

    def move_to(self, q: np.ndarray) -> None:
        """Move to joint configuration q and return once the robot is at rest there."""
        ...


@runtime_checkable
class CalibrationCamera(Protocol):
    """A camera whose capture() returns a tuple whose first element is the colour image (HxWx3 uint8 RGB)."""

    def capture(self) -> tuple[Any, ...]: ...


def capture_views(
    backend: CalibrationBackend,
    camera: CalibrationCamera,
    joint_poses: Sequence[np.ndarray],
    fk: Callable[[np.ndarray], np.ndarray],
    *,
    name_format: str = "view_{:03d}",
    on_view: Callable[[CapturedView], None] | None = None,
) -> list[CapturedView]:
    """Visit each joint configuration, take one frame, and record the flange pose.

    The flange pose is fk of the joints *measured* after the move (read_joints), not of the
    commanded ones, so tracking error does not enter the calibration.
    """
    views = []
    for i, q in enumerate(joint_poses):
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise CalibrationError(f"joint_poses[{i}] must have 7 joint values, got shape {q.shape}")
        backend.move_to(q)
        q_meas = np.asarray(backend.read_joints(), dtype=float).ravel()
        if q_meas.shape != (7,):
            raise CalibrationError(f"backend.read_joints() returned shape {q_meas.shape}, expected (7,)")
        T = np.asarray(fk(q_meas), dtype=float)
        if T.shape != (4, 4):
            raise CalibrationError(f"fk returned shape {T.shape}, expected a 4x4 flange pose")
        frame = camera.capture()
        color = frame[0] if isinstance(frame, tuple) else frame
        color = np.asarray(color)
        if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
            raise CalibrationError(
                f"camera.capture() colour image must be HxWx3 uint8, got {color.dtype} {color.shape}"
            )
        view = CapturedView(name_format.format(i), color.copy(), T, q_meas)
        views.append(view)
        if on_view is not None:
            on_view(view)
    return views


def capture_and_calibrate(
    backend: CalibrationBackend,
    camera: CalibrationCamera,
    joint_poses: Sequence[np.ndarray],
    fk: Callable[[np.ndarray], np.ndarray],
    *,
    setup: str,
    out: str | os.PathLike,
    board: CharucoBoardSpec | None = None,
    intrinsics: Intrinsics | None = None,
    options: CalibrationOptions | None = None,
    save_dir: str | os.PathLike | None = None,
    return_to_start: bool = True,
) -> CalibrationResult:
    """Move the robot through joint_poses, capture a view at each, calibrate and write the extrinsics file.

    setup: "eye-to-hand" or "eye-in-hand". intrinsics: from the camera's metadata; None
    calibrates them from the captured views. save_dir: also keep the captured views there
    (views directory format) so the calibration can be re-run with `--from-dir`.
    return_to_start: move back to the joints read before the first move.
    The extrinsics file is written only if calibration succeeds.
    """
    board = board or CharucoBoardSpec()
    q_start = np.asarray(backend.read_joints(), dtype=float).copy()
    try:
        views = capture_views(backend, camera, joint_poses, fk)
    finally:
        if return_to_start:
            backend.move_to(q_start)
    if save_dir is not None:
        save_views(save_dir, views, board=board, intrinsics=intrinsics)
    result = calibrate_views(views, setup, board=board, intrinsics=intrinsics, options=options)
    save_extrinsics(Path(out), result.to_extrinsics())
    return result
