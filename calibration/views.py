"""Captured calibration views (image + flange pose) and their on-disk directory format.

Directory layout (format "casco-calibration-views", version 1):

    DIR/views.json       the index (below)
    DIR/<name>.png       one colour image per view (stored BGR as PNG; read back as RGB)

views.json:
    {"format": "casco-calibration-views", "version": 1,
     "board": {...CharucoBoardSpec fields...},            optional
     "intrinsics": {...Intrinsics fields...},             optional (null: calibrate from the views)
     "views": [{"name": "view_000", "image": "view_000.png",
                "T_base_flange": [[4x4]], "joints": [q1..q7] or null}, ...]}
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from calibration.board import CharucoBoardSpec
from calibration.errors import CalibrationFormatError
from calibration.intrinsics import Intrinsics, validate_intrinsics_values
from calibration.transforms import is_rigid
from casco_robot.errors import CascoError
from casco_robot.jsondoc import read_json_document as _read_document
from casco_robot.jsondoc import write_json_atomic

BadField = Callable[[str, str], Exception]  # bad(field, problem): the error naming the file and field

VIEWS_FORMAT = "casco-calibration-views"
VIEWS_VERSION = 1
VIEWS_INDEX = "views.json"


@dataclass
class CapturedView:
    """One calibration capture: an RGB image and the flange pose (forward kinematics) when it was taken.

    Fields:
        name: unique view name (also the image file stem on disk).
        image: HxWx3 uint8 RGB (or HxW grey).
        T_base_flange: 4x4 flange pose in the robot base frame.
        joints: the joint positions the pose was computed from, if known.
    """

    name: str
    image: np.ndarray
    T_base_flange: np.ndarray
    joints: np.ndarray | None = None


@dataclass
class ViewSet:
    """A loaded views directory."""

    views: list[CapturedView]
    board: CharucoBoardSpec | None = None
    intrinsics: Intrinsics | None = None


def save_views(
    directory: str | os.PathLike,
    views: Sequence[CapturedView],
    *,
    board: CharucoBoardSpec | None = None,
    intrinsics: Intrinsics | None = None,
) -> Path:
    """Write views as PNG images plus views.json (written last and atomically). Returns the index path."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    names = [v.name for v in views]
    if len(set(names)) != len(names):
        raise CascoError(f"save_views: view names must be unique, got {names}")
    entries = []
    for v in views:
        image_file = f"{v.name}.png"
        img = np.asarray(v.image)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(d / image_file), img):
            raise CascoError(f"save_views: could not write {d / image_file}")
        entries.append(
            {
                "name": v.name,
                "image": image_file,
                "T_base_flange": np.asarray(v.T_base_flange, dtype=float).tolist(),
                "joints": None if v.joints is None else np.asarray(v.joints, dtype=float).tolist(),
            }
        )
    doc = {
        "format": VIEWS_FORMAT,
        "version": VIEWS_VERSION,
        "board": None if board is None else board.to_dict(),
        "intrinsics": None if intrinsics is None else intrinsics.to_dict(),
        "views": entries,
    }
    path = d / VIEWS_INDEX
    write_json_atomic(path, doc)
    return path


def load_views(directory: str | os.PathLike) -> ViewSet:
    """Read a views directory; raises CalibrationFormatError naming the bad field."""
    d = Path(directory)
    path = d / VIEWS_INDEX
    doc, bad = read_json_document(path, VIEWS_FORMAT, VIEWS_VERSION, "no views.json in the directory")
    board = parse_board(doc, bad)
    intrinsics = None
    if doc.get("intrinsics") is not None:
        intrinsics = parse_intrinsics(doc["intrinsics"], lambda f, p: bad(f"intrinsics.{f}", p))
    raw = doc.get("views")
    if not isinstance(raw, list) or not raw:
        raise bad("views", "must be a non-empty list")
    views, seen = [], set()
    for i, e in enumerate(raw):
        where = f"views[{i}]"
        if not isinstance(e, dict):
            raise bad(where, "must be an object")
        name = e.get("name")
        if not isinstance(name, str) or not name or name in seen:
            raise bad(f"{where}.name", f"must be a unique non-empty string, got {name!r}")
        seen.add(name)
        T = parse_transform(e.get("T_base_flange"), lambda p: bad(f"{where}.T_base_flange", p))  # noqa: B023
        image_file = e.get("image")
        if not isinstance(image_file, str) or Path(image_file).is_absolute() or ".." in Path(image_file).parts:
            raise bad(f"{where}.image", f"must be a file name relative to the directory, got {image_file!r}")
        img = cv2.imread(str(d / image_file), cv2.IMREAD_COLOR)
        if img is None:
            raise bad(f"{where}.image", f"cannot read image {image_file!r}")
        joints = e.get("joints")
        if joints is not None:
            try:
                joints = np.asarray(joints, dtype=float).ravel()
            except (TypeError, ValueError):
                raise bad(f"{where}.joints", f"must be a list of numbers or null, got {joints!r}") from None
        views.append(CapturedView(name, cv2.cvtColor(img, cv2.COLOR_BGR2RGB), T, joints))
    return ViewSet(views, board, intrinsics)


def parse_transform(value: Any, bad: Callable[[str], Exception]) -> np.ndarray:
    """A rigid 4x4 transform from a nested list, or from {"position": [3], "quaternion": [w,x,y,z]}.

    bad(problem) builds the exception to raise.
    """
    from casco_robot.geometry import pose_matrix

    if isinstance(value, dict):
        if set(value) != {"position", "quaternion"}:
            raise bad(f"an object must have exactly 'position' and 'quaternion', got {sorted(value)}")
        try:
            p = np.asarray(value["position"], dtype=float)
            q = np.asarray(value["quaternion"], dtype=float)
        except (TypeError, ValueError):
            raise bad("position and quaternion must be lists of numbers") from None
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise bad(f"position must be 3 finite numbers, got {value['position']!r}")
        if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1.0) > 1e-3:
            raise bad(f"quaternion must be 4 numbers (w, x, y, z) of unit norm, got {value['quaternion']!r}")
        return pose_matrix(p, q / np.linalg.norm(q))
    try:
        T = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise bad(f"must be a 4x4 list of numbers or a position+quaternion object, got {value!r}") from None
    if T.shape != (4, 4):
        raise bad(f"must be a 4x4 matrix, got shape {T.shape}")
    if not is_rigid(T, tol=1e-5):
        return _repaired_transform(T, bad)
    return T


# A matrix typed or rounded by hand (4 decimals: 2.6e-5 off orthonormal) is still the pose meant; beyond
# this it is another matrix (a scale, a shear, a wrong entry) and re-orthonormalizing would guess.
REPAIR_MAX = 1e-3


class TransformRepairWarning(UserWarning):
    """A transform a little off rigid (rounded digits) was replaced by the nearest rigid transform."""


def _repaired_transform(T: np.ndarray, bad: Callable[[str], Exception]) -> np.ndarray:
    """``T`` (not rigid within 1e-5) re-orthonormalized with a warning when within REPAIR_MAX, else ``bad(...)``
    saying how far off it is and what to do."""
    import warnings

    from calibration.transforms import orthonormalized, rigidity_error

    err = rigidity_error(T)
    if not np.all(np.isfinite(T)):
        raise bad("is not a rigid transform: it holds NaN or infinite entries")
    if np.linalg.det(T[:3, :3]) <= 0:
        raise bad(
            "is not a rigid transform: its rotation block has determinant <= 0 (a reflection or a singular matrix)"
        )
    if err > REPAIR_MAX:
        raise bad(
            f"is not a rigid transform: it is {err:.2g} off (largest entry of R^T R - I, det R - 1, last row - 0 0 0 1; "
            f"up to {REPAIR_MAX:g} is re-orthonormalized, 1e-5 is exact); write the matrix with all its digits or "
            'as {"position": [...], "quaternion": [...]}, or calibrate again'
        )
    fixed = orthonormalized(T)
    warnings.warn(
        str(
            bad(
                f"is {err:.2g} off a rigid transform (more than 1e-5, within {REPAIR_MAX:g}: rounded digits?); "
                f"using the nearest rigid transform, {np.abs(fixed - T).max():.2g} away; write the matrix with all "
                "its digits to silence this"
            )
        ),
        TransformRepairWarning,
        stacklevel=3,
    )
    return fixed


def parse_intrinsics(value: Any, bad: BadField) -> Intrinsics:
    """Intrinsics from a dict; bad(field, problem) builds the exception to raise."""
    if not isinstance(value, dict):
        raise bad("", f"must be an object, got {value!r}")
    required = ("width", "height", "fx", "fy", "cx", "cy")
    for k in required:
        if k not in value:
            raise bad(k, "missing")
    unknown = set(value) - set(required) - {"distortion"}
    if unknown:
        raise bad(sorted(unknown)[0], f"unknown field; valid: {', '.join((*required, 'distortion'))}")
    dist = value.get("distortion", [])
    width, height, fx, fy, cx, cy = (value[k] for k in required)
    problems = validate_intrinsics_values(width, height, fx, fy, cx, cy, dist)
    if problems:
        raise bad(*problems[0])
    return Intrinsics(width, height, fx, fy, cx, cy, tuple(dist))


def parse_board(doc: dict[str, Any], bad: BadField) -> CharucoBoardSpec | None:
    """The optional ``board`` field of a calibration document (None when absent)."""
    if doc.get("board") is None:
        return None
    try:
        return CharucoBoardSpec.from_dict(doc["board"])
    except (CascoError, TypeError) as exc:
        raise bad("board", str(exc)) from None


def read_json_document(path: Path, fmt: str, version: int, missing: str) -> tuple[dict[str, Any], BadField]:
    """The JSON object in ``path`` with its ``format`` and ``version`` checked, and a ``bad(field, problem)``
    that builds the CalibrationFormatError naming this file."""
    return _read_document(path, fmt, version, missing, CalibrationFormatError)
