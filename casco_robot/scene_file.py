"""The scene file: ``save_scene`` / ``load_scene`` (a folder with ``scene.json``, meshes as OBJ
files and optional crops), ``scene_to_json``, and the OBJ reader and writer. The scene's types are
:mod:`casco_robot.scene`; every field read is checked, and an error names the file and the field.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from casco_robot.errors import OutputError, SceneFormatError
from casco_robot.jsondoc import current_umask
from casco_robot.scene import (
    FORMAT_NAME,
    FORMAT_VERSION,
    GOAL_KINDS,
    RISK_LEVELS,
    SHAPE_KINDS,
    SHAPE_SIZE_LEN,
    Goal,
    MovableObject,
    Pose,
    Scene,
    Shape,
    StaticObstacle,
    Workspace,
)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a triangle mesh as a Wavefront OBJ file (vertices in m)."""
    lines = ["# casco-robot convex part"]
    lines += ["v %r %r %r" % tuple(float(c) for c in v) for v in vertices]
    lines += ["f %d %d %d" % tuple(int(i) + 1 for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangle faces of an OBJ file (polygons fan-triangulated); ValueError if it is no convex part."""
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    for _ln, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if not parts or parts[0].startswith("#"):
            continue
        if parts[0] == "v":
            verts.append([float(x) for x in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) for p in parts[1:]]
            for k in range(1, len(idx) - 1):  # fan-triangulate polygons
                faces.append([idx[0] - 1, idx[k] - 1, idx[k + 1] - 1])
    v = np.array(verts, dtype=float).reshape(-1, 3)
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) < 4:
        raise ValueError(f"mesh has {len(v)} vertices; a convex part needs at least 4")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError("face index out of range")
    return v, f


# ----------------------------------------------------------------------------- saving


def _pose_json(p: Pose) -> dict[str, Any]:
    return {"position": list(p.position), "quaternion": list(p.quaternion)}


def _safe_filename(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _file_stems(names: list[str]) -> dict[str, str]:
    """A file name stem per body name, distinct even on a case-blind disk and stable across saves.

    A name that is already a safe file name is its own stem; any other (``mug 1``, ``Mug_1``
    beside ``mug_1``) gets its safe form plus 8 hex digits of its SHA-256, so two names that
    sanitise alike never share a file; a clash left after that gets a counter, in scene order."""
    import hashlib

    stems: dict[str, str] = {}
    used: set[str] = set()
    plain = {n.casefold() for n in names if _safe_filename(n) == n and not n.startswith(".")}
    for name in names:
        stem = _safe_filename(name)
        if stem != name or stem.startswith(".") or stem.casefold() in used:
            stem = f"{stem.lstrip('.') or 'body'}-{hashlib.sha256(name.encode('utf-8')).hexdigest()[:8]}"
        base, k = stem, 2
        while stem.casefold() in used or (stem != name and stem.casefold() in plain):
            stem, k = f"{base}-{k}", k + 1
        used.add(stem.casefold())
        stems[name] = stem
    return stems


MeshWriter = Callable[[str, Shape], None]  # (path relative to the scene folder, mesh part)
CropWriter = Callable[[str, np.ndarray], None]  # (path relative to the scene folder, RGB image)


def scene_to_json(
    scene: Scene, mesh_writer: MeshWriter | None = None, crop_writer: CropWriter | None = None
) -> dict[str, Any]:
    """The scene as the JSON document of the scene file format (meshes and crops through the writers)."""
    stems = _file_stems([o.name for o in scene.objects] + [s.name for s in scene.statics])

    def shapes_json(owner: str, shapes: list[Shape]) -> list[dict[str, Any]]:
        out = []
        for k, s in enumerate(shapes):
            d: dict[str, Any] = {"kind": s.kind}
            if s.kind == "mesh":
                rel = f"meshes/{stems[owner]}_{k}.obj"
                if mesh_writer:
                    mesh_writer(rel, s)
                d["file"] = rel
            else:
                d["size"] = list(s.size)
            d.update(_pose_json(s.pose))
            out.append(d)
        return out

    g = scene.goal
    goal: dict[str, Any] = {"kind": g.kind}
    if g.kind == "joints":
        if g.q is None:
            raise ValueError(f"scene '{scene.name}': a joints goal without q")
        goal["q"] = list(g.q)
    elif g.kind == "pose":
        if g.pose is None:
            raise ValueError(f"scene '{scene.name}': a pose goal without pose")
        goal.update(_pose_json(g.pose))
    else:
        goal["target"] = g.target
        goal["standoff"] = g.standoff
    objects = []
    for o in scene.objects:
        crop = None
        if o.crop is not None:
            crop = f"crops/{stems[o.name]}.png"
            if crop_writer:
                crop_writer(crop, o.crop)
        objects.append(
            {
                "name": o.name,
                "label": o.label,
                "pose": _pose_json(o.pose),
                "mass": o.mass,
                "friction": o.friction,
                "risk_level": o.risk_level,
                "risk_rationale": o.risk_rationale,
                "never_disturb": o.never_disturb,
                "rgba": list(o.rgba),
                "crop": crop,
                "shapes": shapes_json(o.name, o.shapes),
            }
        )
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "name": scene.name,
        "robot_base": _pose_json(scene.robot_base),
        "q_start": list(scene.q_start),
        "goal": goal,
        "workspace": {"lower": list(scene.workspace.lower), "upper": list(scene.workspace.upper)},
        "statics": [
            {
                "name": s.name,
                "pose": _pose_json(s.pose),
                "friction": s.friction,
                "rgba": list(s.rgba),
                "shapes": shapes_json(s.name, s.shapes),
            }
            for s in scene.statics
        ],
        "objects": objects,
        "metadata": scene.metadata,
    }


def save_scene(scene: Scene, path: str | os.PathLike) -> Path:
    """Write ``scene`` as a scene directory at ``path``, atomically (all or nothing)."""
    import cv2

    from casco_robot.jsondoc import check_writable_dir

    target = Path(path)
    if target.name == "scene.json":
        target = target.parent
    if target.exists() and not target.is_dir():
        raise OutputError(f"cannot save a scene folder at {target}: it is a file")
    check_writable_dir(target.parent)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"cannot save scene {target}: cannot create folder {target.parent}: {e.strerror or e}"
        ) from None
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it 0700; a saved scene is an ordinary folder
        (tmp / "meshes").mkdir()
        (tmp / "crops").mkdir()

        def mesh_writer(rel: str, s: Shape) -> None:
            if s.vertices is None or s.faces is None:
                raise ValueError(f"mesh part {rel} has no vertices or faces")
            write_obj(tmp / rel, s.vertices, s.faces)

        def crop_writer(rel: str, img: np.ndarray) -> None:
            if not cv2.imwrite(
                str(tmp / rel), cv2.cvtColor(np.ascontiguousarray(img, dtype=np.uint8), cv2.COLOR_RGB2BGR)
            ):
                raise OSError(f"could not write crop {rel}")

        doc = scene_to_json(scene, mesh_writer, crop_writer)
        (tmp / "scene.json").write_text(json.dumps(doc, indent=1, allow_nan=False))
        old = None
        if target.exists():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot save scene {target}: {e.strerror or e}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target


# ----------------------------------------------------------------------------- loading


class _Reader:
    """Walks a JSON document, raising SceneFormatError with the field's path on the first bad value."""

    def __init__(self, file: Path) -> None:
        self.file = file

    def fail(self, path: str, problem: str) -> NoReturn:
        raise SceneFormatError(self.file, path, problem)

    def get(self, d: Any, key: str, path: str, optional: bool = False, default: Any = None) -> Any:
        if not isinstance(d, dict):
            self.fail(path, f"expected an object, got {type(d).__name__}")
        if key not in d:
            if optional:
                return default
            self.fail(f"{path}.{key}" if path else key, "missing")
        return d[key]

    def number(self, v: Any, path: str, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(path, f"expected a number, got {type(v).__name__} {v!r}")
        if not np.isfinite(v):
            self.fail(path, f"must be finite, got {v!r}")
        if positive and v <= 0:
            self.fail(path, f"must be > 0, got {v!r}")
        return float(v)

    def string(self, v: Any, path: str) -> str:
        if not isinstance(v, str) or not v:
            self.fail(path, f"expected a non-empty string, got {type(v).__name__} {v!r}")
        return v

    def vector(self, v: Any, n: int, path: str) -> tuple[float, ...]:
        if not isinstance(v, list):
            self.fail(path, f"expected a list of {n} numbers, got {type(v).__name__}")
        if len(v) != n:
            self.fail(path, f"expected {n} numbers, got {len(v)}")
        return tuple(self.number(x, f"{path}[{i}]") for i, x in enumerate(v))

    def vector3(self, v: Any, path: str) -> tuple[float, float, float]:
        x, y, z = self.vector(v, 3, path)
        return x, y, z

    def vector4(self, v: Any, path: str) -> tuple[float, float, float, float]:
        a, b, c, d = self.vector(v, 4, path)
        return a, b, c, d

    def quaternion(self, v: Any, path: str) -> tuple[float, float, float, float]:
        q = self.vector4(v, path)
        n = float(np.linalg.norm(q))
        if abs(n - 1.0) > 1e-6:
            self.fail(path, f"quaternion (w, x, y, z) must have unit norm, has norm {n:.6g}")
        return q

    def pose(self, d: Any, path: str) -> Pose:
        return Pose(
            self.vector3(self.get(d, "position", path), f"{path}.position"),
            self.quaternion(self.get(d, "quaternion", path), f"{path}.quaternion"),
        )

    def rgba(self, v: Any, path: str) -> tuple[float, float, float, float]:
        c = self.vector4(v, path)
        if not all(0.0 <= x <= 1.0 for x in c):
            self.fail(path, f"rgba components must lie in [0, 1], got {list(c)}")
        return c


def _load_shape(r: _Reader, root: Path, d: Any, path: str) -> Shape:
    kind = r.get(d, "kind", path)
    if kind not in SHAPE_KINDS:
        r.fail(f"{path}.kind", f"unknown shape kind {kind!r}; valid kinds are {list(SHAPE_KINDS)}")
    pose = Pose(
        r.vector3(r.get(d, "position", path), f"{path}.position"),
        r.quaternion(r.get(d, "quaternion", path), f"{path}.quaternion"),
    )
    if kind == "mesh":
        rel = r.string(r.get(d, "file", path), f"{path}.file")
        f = (root / rel).resolve()
        if root.resolve() not in f.parents:
            r.fail(f"{path}.file", f"mesh path {rel!r} leaves the scene directory")
        if not f.is_file():
            r.fail(f"{path}.file", f"mesh file {rel!r} does not exist")
        try:
            v, faces = read_obj(f)
        except (ValueError, UnicodeDecodeError) as e:
            r.fail(f"{path}.file", f"mesh file {rel!r} is not a valid OBJ: {e}")
        return Shape("mesh", (), pose, v, faces)
    n = SHAPE_SIZE_LEN[kind]
    size = r.vector(r.get(d, "size", path), n, f"{path}.size")
    if any(s <= 0 for s in size):
        r.fail(f"{path}.size", f"sizes must be > 0, got {list(size)}")
    return Shape(kind, size, pose)


def _load_shapes(r: _Reader, root: Path, d: Any, path: str) -> list[Shape]:
    shapes = r.get(d, "shapes", path)
    if not isinstance(shapes, list) or not shapes:
        r.fail(f"{path}.shapes", "expected a non-empty list of shapes")
    return [_load_shape(r, root, s, f"{path}.shapes[{k}]") for k, s in enumerate(shapes)]


def _read_document(r: _Reader) -> dict[str, Any]:
    """The scene file's JSON object, its format name and version checked."""
    file = r.file
    if not file.is_file():
        raise SceneFormatError(file, "<file>", "no such scene file")
    from casco_robot.textfile import NotText, decode_text

    try:
        doc = json.loads(decode_text(file.read_bytes()))
    except json.JSONDecodeError as e:
        raise SceneFormatError(file, "<file>", f"not valid JSON (truncated or corrupted?): {e}") from None
    except NotText as e:
        raise SceneFormatError(file, "<file>", e.problem) from None
    if not isinstance(doc, dict):
        r.fail("<root>", "expected a JSON object")
    if r.get(doc, "format", "") != FORMAT_NAME:
        r.fail("format", f"expected {FORMAT_NAME!r}, got {doc.get('format')!r}")
    version = r.get(doc, "version", "")
    if version != FORMAT_VERSION:
        r.fail("version", f"unsupported version {version!r}; this build reads version {FORMAT_VERSION}")
    return doc


def _load_goal(r: _Reader, gd: Any) -> Goal:
    """The ``goal`` section: joints, a TCP pose or a target object (checked against the objects later)."""
    kind = r.get(gd, "kind", "goal")
    if kind == "joints":
        return Goal("joints", q=r.vector(r.get(gd, "q", "goal"), 7, "goal.q"))
    if kind == "pose":
        return Goal("pose", pose=r.pose(gd, "goal"))
    if kind == "object":
        return Goal(
            "object",
            target=r.string(r.get(gd, "target", "goal"), "goal.target"),
            standoff=r.number(r.get(gd, "standoff", "goal", True, 0.10), "goal.standoff", positive=True),
        )
    r.fail("goal.kind", f"unknown goal kind {kind!r}; valid kinds are {list(GOAL_KINDS)}")


def _load_workspace(r: _Reader, wd: Any) -> Workspace:
    """The ``workspace`` section: a box whose lower corner is below its upper one on every axis."""
    ws = Workspace(
        r.vector3(r.get(wd, "lower", "workspace"), "workspace.lower"),
        r.vector3(r.get(wd, "upper", "workspace"), "workspace.upper"),
    )
    if not all(a < b for a, b in zip(ws.lower, ws.upper)):
        r.fail("workspace", f"lower {list(ws.lower)} must be below upper {list(ws.upper)} on every axis")
    return ws


def _load_statics(r: _Reader, root: Path, statics_doc: Any) -> list[StaticObstacle]:
    """The ``statics`` list."""
    if not isinstance(statics_doc, list):
        r.fail("statics", "expected a list")
    statics = []
    for i, sd in enumerate(statics_doc):
        sp = f"statics[{i}]"
        statics.append(
            StaticObstacle(
                name=r.string(r.get(sd, "name", sp), f"{sp}.name"),
                shapes=_load_shapes(r, root, sd, sp),
                pose=r.pose(r.get(sd, "pose", sp), f"{sp}.pose"),
                friction=r.number(r.get(sd, "friction", sp), f"{sp}.friction", positive=True),
                rgba=r.rgba(r.get(sd, "rgba", sp), f"{sp}.rgba"),
            )
        )
    return statics


def _load_crop(r: _Reader, root: Path, od: Any, op: str) -> np.ndarray | None:
    """An object's optional color crop (RGB), read from its PNG file."""
    crop_rel = r.get(od, "crop", op, True, None)
    if crop_rel is None:
        return None
    import cv2

    crop_rel = r.string(crop_rel, f"{op}.crop")
    img = cv2.imread(str(root / crop_rel), cv2.IMREAD_COLOR)
    if img is None:
        r.fail(f"{op}.crop", f"crop image {crop_rel!r} is missing or unreadable")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _load_object(r: _Reader, root: Path, od: Any, op: str) -> MovableObject:
    """One entry of the ``objects`` list (its risk fields and crop are checked first, as always)."""
    level = r.get(od, "risk_level", op)
    if level is not None and (isinstance(level, bool) or level not in RISK_LEVELS):
        r.fail(
            f"{op}.risk_level",
            f"unknown risk level {level!r}; valid levels are 0 (negligible) .. 4 (critical) or null",
        )
    rationale = r.get(od, "risk_rationale", op, True, None)
    if rationale is not None and not isinstance(rationale, str):
        r.fail(f"{op}.risk_rationale", "expected a string or null")
    nd = r.get(od, "never_disturb", op)
    if not isinstance(nd, bool):
        r.fail(f"{op}.never_disturb", f"expected true or false, got {nd!r}")
    crop = _load_crop(r, root, od, op)
    return MovableObject(
        name=r.string(r.get(od, "name", op), f"{op}.name"),
        label=r.string(r.get(od, "label", op), f"{op}.label"),
        shapes=_load_shapes(r, root, od, op),
        pose=r.pose(r.get(od, "pose", op), f"{op}.pose"),
        mass=r.number(r.get(od, "mass", op), f"{op}.mass", positive=True),
        friction=r.number(r.get(od, "friction", op), f"{op}.friction", positive=True),
        risk_level=level,
        risk_rationale=rationale,
        never_disturb=nd,
        rgba=r.rgba(r.get(od, "rgba", op), f"{op}.rgba"),
        crop=crop,
    )


def _load_objects(r: _Reader, root: Path, objects_doc: Any) -> list[MovableObject]:
    """The ``objects`` list."""
    if not isinstance(objects_doc, list):
        r.fail("objects", "expected a list")
    return [_load_object(r, root, od, f"objects[{i}]") for i, od in enumerate(objects_doc)]


def load_scene(path: str | os.PathLike) -> Scene:
    """Read and validate a scene directory (or its ``scene.json``). Raises SceneFormatError naming the bad field.

    The sections are read in file order (header, base, start, goal, workspace, statics, objects,
    metadata), so the field named is the first bad one."""
    p = Path(path)
    file = p / "scene.json" if p.is_dir() else p
    root = file.parent
    r = _Reader(file)
    doc = _read_document(r)
    name = r.string(r.get(doc, "name", ""), "name")
    base = r.pose(r.get(doc, "robot_base", ""), "robot_base")
    q_start = r.vector(r.get(doc, "q_start", ""), 7, "q_start")
    goal = _load_goal(r, r.get(doc, "goal", ""))
    ws = _load_workspace(r, r.get(doc, "workspace", ""))
    statics = _load_statics(r, root, r.get(doc, "statics", ""))
    objects = _load_objects(r, root, r.get(doc, "objects", ""))
    metadata = r.get(doc, "metadata", "", True, {})
    if not isinstance(metadata, dict):
        r.fail("metadata", "expected an object")
    if goal.kind == "object" and goal.target not in [o.name for o in objects]:
        r.fail("goal.target", f"no movable object named {goal.target!r}; objects are {[o.name for o in objects]}")
    try:
        return Scene(name, statics, objects, q_start, goal, base, ws, metadata)
    except ValueError as e:
        r.fail("objects", str(e))
