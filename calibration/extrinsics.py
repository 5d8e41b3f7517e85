"""The extrinsics file: where the camera is, as perception consumes it.

Format "casco-extrinsics", version 1 (JSON; see docs/calibration.md):

    {"format": "casco-extrinsics", "version": 1,
     "setup": "eye-to-hand" | "eye-in-hand",
     "T_base_camera": [[4x4]]            (eye-to-hand)  -- or {"position": [x,y,z], "quaternion": [w,x,y,z]}
     "T_flange_camera": [[4x4]]          (eye-in-hand)  -- same two encodings
     "T_flange_board" | "T_base_board":  optional, the board pose solved alongside
     "intrinsics": {"width", "height", "fx", "fy", "cx", "cy", "distortion": [...]},
     "board": {...}                      optional, the ChArUco board used
     "method": "PARK",                   the hand-eye solver
     "residuals": {"views_used": n, "position_mm": {...}, "rotation_deg": {...}, ...},
     "created": "2026-12-12T11:00:00+00:00"}

Lengths are metres; transforms map points of the right-hand frame into the left-hand one
(T_base_camera maps camera-frame points into the robot base frame); camera frame is OpenCV's
(x right, y down, z forward).
"""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from calibration.board import CharucoBoardSpec
from calibration.errors import CalibrationError
from calibration.handeye import METHODS, SETUPS
from calibration.intrinsics import Intrinsics
from calibration.transforms import is_rigid
from calibration.views import parse_board, parse_intrinsics, parse_transform, read_json_document, write_json_atomic
from casco_robot.errors import CascoError

EXTRINSICS_FORMAT = "casco-extrinsics"
EXTRINSICS_VERSION = 1

_CAMERA_KEY = {"eye-to-hand": "T_base_camera", "eye-in-hand": "T_flange_camera"}
_BOARD_KEY = {"eye-to-hand": "T_flange_board", "eye-in-hand": "T_base_board"}
_KNOWN_KEYS = {
    "format",
    "version",
    "setup",
    "intrinsics",
    "board",
    "method",
    "residuals",
    "created",
    *_CAMERA_KEY.values(),
    *_BOARD_KEY.values(),
}


@dataclass
class Extrinsics:
    """A calibrated camera: intrinsics and its rigid pose relative to the robot.

    Fields:
        setup: "eye-to-hand" (camera fixed in the base frame) or "eye-in-hand" (camera on the flange).
        T_camera: T_base_camera (eye-to-hand) or T_flange_camera (eye-in-hand), 4x4.
        intrinsics: the camera's intrinsics.
        method: hand-eye solver that produced it.
        residuals: residual summary (see HandEyeResult.summary).
        created: ISO 8601 timestamp.
        T_board: board pose solved alongside (T_flange_board / T_base_board), if known.
        board: the board used, if known.
    """

    setup: str
    T_camera: np.ndarray
    intrinsics: Intrinsics
    method: str
    residuals: dict[str, Any] = field(default_factory=dict)
    created: str = ""
    T_board: np.ndarray | None = None
    board: CharucoBoardSpec | None = None

    @property
    def T_base_camera(self) -> np.ndarray:
        """The fixed camera pose in the robot base frame (eye-to-hand only)."""
        if self.setup != "eye-to-hand":
            raise CalibrationError(
                "eye-in-hand camera: its base-frame pose depends on the arm; use camera_in_base(T_base_flange)"
            )
        return self.T_camera.copy()

    def camera_in_base(self, T_base_flange: np.ndarray | None = None) -> np.ndarray:
        """T_base_camera; eye-in-hand needs the current flange pose (forward kinematics)."""
        if self.setup == "eye-to-hand":
            return self.T_camera.copy()
        if T_base_flange is None:
            raise CalibrationError("eye-in-hand camera: camera_in_base needs T_base_flange")
        return np.asarray(T_base_flange, dtype=float) @ self.T_camera


def save_extrinsics(path: str | os.PathLike, extrinsics: Extrinsics) -> Path:
    """Write an extrinsics file atomically (a reader never sees a partial file)."""
    e = extrinsics
    if e.setup not in SETUPS:
        raise CascoError(f"save_extrinsics: setup {e.setup!r} is unknown; valid: {', '.join(SETUPS)}")
    for name, T in (("T_camera", e.T_camera), ("T_board", e.T_board)):
        if T is not None and not is_rigid(np.asarray(T, dtype=float), tol=1e-6):
            raise CascoError(f"save_extrinsics: {name} is not a rigid 4x4 transform")
    if e.method not in METHODS:
        raise CascoError(f"save_extrinsics: method {e.method!r} is unknown; valid: {', '.join(METHODS)}")
    doc: dict[str, Any] = {
        "format": EXTRINSICS_FORMAT,
        "version": EXTRINSICS_VERSION,
        "setup": e.setup,
        _CAMERA_KEY[e.setup]: np.asarray(e.T_camera, dtype=float).tolist(),
    }
    if e.T_board is not None:
        doc[_BOARD_KEY[e.setup]] = np.asarray(e.T_board, dtype=float).tolist()
    doc["intrinsics"] = e.intrinsics.to_dict()
    if e.board is not None:
        doc["board"] = e.board.to_dict()
    doc["method"] = e.method
    doc["residuals"] = _jsonable(e.residuals)
    doc["created"] = e.created or dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    path = Path(path)
    write_json_atomic(path, doc)
    return path


def load_extrinsics(path: str | os.PathLike) -> Extrinsics:
    """Read and validate an extrinsics file. Raises CalibrationFormatError naming the bad field."""
    path = Path(path)
    doc, bad = read_json_document(path, EXTRINSICS_FORMAT, EXTRINSICS_VERSION, "file does not exist")
    unknown = set(doc) - _KNOWN_KEYS
    if unknown:
        raise bad(sorted(unknown)[0], f"unknown field; valid: {', '.join(sorted(_KNOWN_KEYS))}")
    setup = doc.get("setup")
    if setup not in SETUPS:
        raise bad("setup", f"must be one of {', '.join(SETUPS)}, got {setup!r}")
    cam_key, board_key = _CAMERA_KEY[setup], _BOARD_KEY[setup]
    other = [k for k in (*_CAMERA_KEY.values(), *_BOARD_KEY.values()) if k in doc and k not in (cam_key, board_key)]
    if other:
        raise bad(other[0], f"does not belong to a {setup} calibration (expected {cam_key})")
    if cam_key not in doc:
        raise bad(cam_key, f"missing (a {setup} calibration needs it)")
    T_camera = parse_transform(doc[cam_key], lambda p: bad(cam_key, p))
    T_board = parse_transform(doc[board_key], lambda p: bad(board_key, p)) if doc.get(board_key) is not None else None
    if "intrinsics" not in doc:
        raise bad("intrinsics", "missing")
    intrinsics = parse_intrinsics(doc["intrinsics"], lambda f, p: bad(f"intrinsics.{f}" if f else "intrinsics", p))
    board = parse_board(doc, bad)
    method = doc.get("method")
    if method not in METHODS:
        raise bad("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    residuals = doc.get("residuals")
    if not isinstance(residuals, dict):
        raise bad("residuals", f"must be an object, got {residuals!r}")
    for k in ("position_mm", "rotation_deg"):
        block = residuals.get(k)
        if block is not None and (
            not isinstance(block, dict)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in block.values())
        ):
            raise bad(f"residuals.{k}", f"must map statistics to non-negative numbers, got {block!r}")
    created = doc.get("created")
    if not isinstance(created, str) or not _is_iso_datetime(created):
        raise bad("created", f"must be an ISO 8601 date-time string, got {created!r}")
    return Extrinsics(setup, T_camera, intrinsics, method, residuals, created, T_board, board)


def _is_iso_datetime(text: str) -> bool:
    try:
        dt.datetime.fromisoformat(text)
    except ValueError:
        return False
    return True


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x
