"""The shared scene model: statics, movable objects, arrangement, goal, and the scene file format.

File format ``casco-scene`` version 1 (a directory):

    my_scene/
      scene.json          the description below
      meshes/<name>.obj   convex parts given as meshes (``v``/``f`` lines, full float precision)
      crops/<name>.png    optional color crop of a movable object (for the risk estimator)

``scene.json``::

    {
      "format": "casco-scene", "version": 1, "name": "tabletop-3",
      "robot_base": {"position": [x, y, z], "quaternion": [w, x, y, z]},
      "q_start": [7 floats, rad],
      "goal": {"kind": "joints", "q": [7 floats]}
            | {"kind": "pose", "position": [...], "quaternion": [...]}
            | {"kind": "object", "target": "<object name>", "standoff": 0.10},
      "workspace": {"lower": [x, y, z], "upper": [x, y, z]},
      "statics": [{"name", "pose", "friction", "rgba", "shapes": [shape, ...]}],
      "objects": [{"name", "label", "pose", "mass" (kg, > 0), "friction" (> 0),
                   "risk_level" (0..4 or null = not yet assessed), "risk_rationale" (str or null),
                   "never_disturb" (bool), "rgba", "crop" (relative png path or null),
                   "shapes": [shape, ...]}],
      "metadata": {...free-form JSON...}
    }

A shape is one convex part in its body's frame: ``{"kind": "box", "size": [hx, hy, hz]}``,
``{"kind": "cylinder", "size": [radius, half_height]}`` (axis z), ``{"kind": "sphere",
"size": [radius]}`` or ``{"kind": "mesh", "file": "meshes/x.obj"}``, each with ``"position"``
and ``"quaternion"`` (w, x, y, z). Quaternions must have unit norm within 1e-6.

Saving writes a sibling temporary directory and swaps it in, so a failed save leaves the
previous file (or nothing) in place, never half a scene.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal, NoReturn, SupportsFloat

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.errors import OutputError, SceneFormatError
from casco_robot.geometry import normalize_quaternion, quat_angle
from casco_robot.jsondoc import current_umask

FORMAT_NAME = "casco-scene"
FORMAT_VERSION = 1
RISK_LEVELS = (0, 1, 2, 3, 4)
SHAPE_KINDS = ("box", "cylinder", "sphere", "mesh")
SHAPE_SIZE_LEN = {"box": 3, "cylinder": 2, "sphere": 1}
GOAL_KINDS = ("joints", "pose", "object")

# Arrangement keys quantize far finer than any displacement tolerance (1 cm, 10 deg):
# 1 micrometre and 1e-6 of a quaternion component.
KEY_POSITION_QUANTUM = 1e-6
KEY_QUATERNION_QUANTUM = 1e-6


# ----------------------------------------------------------------------------- poses


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position (m) and unit quaternion (w, x, y, z)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @staticmethod
    def of(position: Iterable[SupportsFloat], quaternion: Iterable[SupportsFloat] = (1.0, 0.0, 0.0, 0.0)) -> Pose:
        """A Pose from any position (3) and quaternion (4) sequences (stored as float tuples)."""
        x, y, z = (float(v) for v in position)
        w, qx, qy, qz = (float(v) for v in quaternion)
        return Pose((x, y, z), (w, qx, qy, qz))

    @property
    def p(self) -> np.ndarray:
        """The position as a (3,) array (m)."""
        return np.array(self.position)

    @property
    def q(self) -> np.ndarray:
        """The quaternion (w, x, y, z) as a (4,) array."""
        return np.array(self.quaternion)

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous transform."""
        from casco_robot.geometry import pose_matrix

        return pose_matrix(self.position, self.quaternion)


# ----------------------------------------------------------------------------- arrangement


class Arrangement:
    """Poses of all movable objects, in scene order. Immutable; hashed and compared by a canonical key.

    The key quantizes positions to 1 um and quaternions (w >= 0) to 1e-6, so two arrangements
    the planner cannot tell apart physically share a key, while any real displacement changes it.
    """

    __slots__ = ("positions", "quaternions", "key", "_hash")

    def __init__(self, positions: ArrayLike, quaternions: ArrayLike) -> None:
        p = np.array(positions, dtype=float).reshape(-1, 3)
        q = normalize_quaternion(np.array(quaternions, dtype=float).reshape(-1, 4))
        if len(p) != len(q):
            raise ValueError(f"arrangement has {len(p)} positions but {len(q)} quaternions")
        p.setflags(write=False)
        q.setflags(write=False)
        self.positions = p
        self.quaternions = q
        kp = np.round(p / KEY_POSITION_QUANTUM).astype(np.int64)
        kq = np.round(q / KEY_QUATERNION_QUANTUM).astype(np.int64)
        self.key = kp.tobytes() + kq.tobytes()
        self._hash = hash(self.key)

    def __len__(self) -> int:
        return len(self.positions)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Arrangement) and self.key == other.key

    def __repr__(self) -> str:
        return f"Arrangement(m={len(self)}, key={self._hash & 0xFFFFFFFF:08x})"

    def pose(self, i: int) -> Pose:
        """Pose of object i."""
        return Pose.of(self.positions[i], self.quaternions[i])

    def deviation(self, reference: Arrangement) -> tuple[np.ndarray, np.ndarray]:
        """Per-object position distance (m) and rotation angle (rad) from ``reference``."""
        dp = np.linalg.norm(self.positions - reference.positions, axis=1)
        dr = quat_angle(self.quaternions, reference.quaternions)
        return dp, dr

    def max_deviation(self, reference: Arrangement) -> tuple[float, float]:
        """Largest position (m) and rotation (rad) deviation of any object from ``reference``."""
        dp, dr = self.deviation(reference)
        return (float(dp.max(initial=0.0)), float(dr.max(initial=0.0)))

    def displaced_mask(self, reference: Arrangement, position_tol: float, rotation_tol: float) -> np.ndarray:
        """Boolean per object: out of ``position_tol`` (m) or ``rotation_tol`` (rad) of ``reference``."""
        dp, dr = self.deviation(reference)
        return (dp > position_tol) | (dr > rotation_tol)

    def to_json(self) -> dict[str, Any]:
        """The poses as a JSON-ready dict."""
        return {"positions": self.positions.tolist(), "quaternions": self.quaternions.tolist()}

    @staticmethod
    def from_json(d: dict[str, Any]) -> Arrangement:
        """An Arrangement from :meth:`to_json`'s dict."""
        return Arrangement(d["positions"], d["quaternions"])


# ----------------------------------------------------------------------------- scene parts


def _same_array(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    """Equal arrays (shape and values), or both None."""
    if a is None or b is None:
        return a is b
    return np.array_equal(a, b)


@dataclass(eq=False)
class Shape:
    """One convex part, in the frame of the body that owns it (``pose`` relative to that frame).

    ``size`` in m: box half extents (hx, hy, hz), cylinder (radius, half height) along its z axis,
    sphere (radius); meshes carry ``vertices`` (m) and triangle ``faces`` instead."""

    kind: Literal["box", "cylinder", "sphere", "mesh"]
    size: tuple[float, ...] = ()
    pose: Pose = field(default_factory=Pose)
    vertices: np.ndarray | None = None  # (n, 3) for kind == "mesh"
    faces: np.ndarray | None = None  # (k, 3) int, for kind == "mesh"

    @staticmethod
    def box(half_extents: Iterable[SupportsFloat], pose: Pose | None = None) -> Shape:
        """A box with ``half_extents`` (m) at ``pose`` in the owner's frame."""
        return Shape("box", tuple(float(v) for v in half_extents), pose or Pose())

    @staticmethod
    def cylinder(radius: float, half_height: float, pose: Pose | None = None) -> Shape:
        """A z-axis cylinder (m) at ``pose`` in the owner's frame."""
        return Shape("cylinder", (float(radius), float(half_height)), pose or Pose())

    @staticmethod
    def sphere(radius: float, pose: Pose | None = None) -> Shape:
        """A sphere (m) at ``pose`` in the owner's frame."""
        return Shape("sphere", (float(radius),), pose or Pose())

    @staticmethod
    def mesh(vertices: ArrayLike, faces: ArrayLike, pose: Pose | None = None) -> Shape:
        """A convex mesh part: vertices (n, 3) in m, triangle faces (k, 3)."""
        v = np.asarray(vertices, dtype=float).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        return Shape("mesh", (), pose or Pose(), v, f)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Shape):
            return NotImplemented
        same = self.kind == other.kind and self.size == other.size and self.pose == other.pose
        if self.kind == "mesh":
            same = same and _same_array(self.vertices, other.vertices) and _same_array(self.faces, other.faces)
        return same

    def local_vertices(self) -> np.ndarray:
        """Points of the part in its body frame (box corners, cylinder rim samples, mesh vertices)."""
        if self.kind == "box":
            hx, hy, hz = self.size
            pts = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        elif self.kind == "cylinder":
            r, h = self.size
            a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
            ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
            pts = np.concatenate([np.c_[ring, np.full(24, -h)], np.c_[ring, np.full(24, h)]])
        elif self.kind == "sphere":
            (r,) = self.size
            pts = np.array([[s * r * (i == 0), s * r * (i == 1), s * r * (i == 2)] for i in range(3) for s in (-1, 1)])
        else:
            pts = np.asarray(self.vertices)
        T = self.pose.matrix()
        return pts @ T[:3, :3].T + T[:3, 3]

    def volume(self) -> float:
        """Volume in m^3 (a mesh: of its convex hull)."""
        if self.kind == "box":
            return float(8.0 * np.prod(self.size))
        if self.kind == "cylinder":
            r, h = self.size
            return float(np.pi * r * r * 2 * h)
        if self.kind == "sphere":
            return float(4.0 / 3.0 * np.pi * self.size[0] ** 3)
        import trimesh

        return float(trimesh.Trimesh(self.vertices, self.faces, process=False).convex_hull.volume)


@dataclass(eq=False)
class StaticObstacle:
    """Immutable environment geometry (table, shelf boards, walls): a hard constraint for planning."""

    name: str
    shapes: list[Shape]
    pose: Pose = field(default_factory=Pose)
    friction: float = 0.8
    rgba: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StaticObstacle):
            return NotImplemented
        return (self.name, self.pose, self.friction, self.rgba) == (
            other.name,
            other.pose,
            other.friction,
            other.rgba,
        ) and self.shapes == other.shapes


@dataclass(eq=False)
class MovableObject:
    """A rigid object the robot may push. ``risk_level`` None means not yet assessed.

    ``shapes``: convex parts in the object's frame; ``pose``: the object frame in the world frame;
    ``mass`` in kg (> 0); ``friction``: sliding coefficient (> 0); ``risk_level`` 0..4;
    ``never_disturb``: displacing it makes a transition fail; ``crop``: H x W x 3 uint8 image."""

    name: str
    label: str
    shapes: list[Shape]
    pose: Pose
    mass: float
    friction: float = 0.6
    risk_level: int | None = None
    risk_rationale: str | None = None
    never_disturb: bool = False
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    crop: np.ndarray | None = None  # H x W x 3 uint8 color crop seen by the camera

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, MovableObject):
            return NotImplemented
        a = (
            self.name,
            self.label,
            self.pose,
            self.mass,
            self.friction,
            self.risk_level,
            self.risk_rationale,
            self.never_disturb,
            self.rgba,
        )
        b = (
            other.name,
            other.label,
            other.pose,
            other.mass,
            other.friction,
            other.risk_level,
            other.risk_rationale,
            other.never_disturb,
            other.rgba,
        )
        if a != b or self.shapes != other.shapes:
            return False
        return _same_array(self.crop, other.crop)

    def local_vertices(self) -> np.ndarray:
        """Points of all parts in the object frame (box corners, cylinder rim samples, mesh vertices)."""
        return np.concatenate([s.local_vertices() for s in self.shapes])

    def volume(self) -> float:
        """Summed volume of the parts (m^3)."""
        return float(sum(s.volume() for s in self.shapes))


@dataclass(frozen=True)
class Goal:
    """Where the arm must go: a joint configuration, an end-effector (TCP) pose, or a pre-grasp at a target object.

    ``q``: 7 joint angles (rad); ``pose``: TCP pose in the world frame; ``target``: object name,
    reached at a pre-grasp pose ``standoff`` m in front of its surface."""

    kind: Literal["joints", "pose", "object"]
    q: tuple[float, ...] | None = None
    pose: Pose | None = None
    target: str | None = None
    standoff: float = 0.10

    @staticmethod
    def joints(q: Iterable[SupportsFloat]) -> Goal:
        """A goal joint configuration (rad)."""
        return Goal("joints", q=tuple(float(v) for v in q))

    @staticmethod
    def at_pose(pose: Pose) -> Goal:
        """A goal end-effector pose (resolved by IK)."""
        return Goal("pose", pose=pose)

    @staticmethod
    def at_object(target: str, standoff: float = 0.10) -> Goal:
        """A goal pre-grasp of object ``target`` at ``standoff`` (m) (resolved by IK)."""
        return Goal("object", target=target, standoff=float(standoff))


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box in the world frame; an object leaving it is a planning failure."""

    lower: tuple[float, float, float] = (-1.5, -1.5, -0.1)
    upper: tuple[float, float, float] = (1.5, 1.5, 2.0)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean per point (n, 3): inside the workspace box."""
        p = np.atleast_2d(points)
        return np.all((p >= np.array(self.lower)) & (p <= np.array(self.upper)), axis=1)


@dataclass(eq=False)
class Scene:
    """Everything the planner needs to know about one planning episode's world.

    Poses are in the world frame (z up, m); ``robot_base`` is the Panda base's pose in it;
    ``q_start`` holds the 7 arm joint angles (rad); objects are in scene order (bit i of every
    object-set bitmask = ``objects[i]``)."""

    name: str
    statics: list[StaticObstacle]
    objects: list[MovableObject]
    q_start: tuple[float, ...]
    goal: Goal
    robot_base: Pose = field(default_factory=Pose)
    workspace: Workspace = field(default_factory=Workspace)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [o.name for o in self.objects] + [s.name for s in self.statics]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"scene '{self.name}': duplicate names {sorted(dup)}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scene):
            return NotImplemented
        a = (self.name, self.q_start, self.goal, self.robot_base, self.workspace, self.metadata)
        b = (other.name, other.q_start, other.goal, other.robot_base, other.workspace, other.metadata)
        return a == b and self.statics == other.statics and self.objects == other.objects

    @property
    def object_names(self) -> tuple[str, ...]:
        """The movable objects' names in scene order."""
        return tuple(o.name for o in self.objects)

    def object_index(self, name: str) -> int:
        """Scene index of the object named ``name``; KeyError naming the known ones."""
        for i, o in enumerate(self.objects):
            if o.name == name:
                return i
        raise KeyError(f"no movable object named '{name}'; objects are {list(self.object_names)}")

    def arrangement(self) -> Arrangement:
        """The movable objects' current poses (X0 of a planning episode)."""
        if not self.objects:
            return Arrangement(np.zeros((0, 3)), np.zeros((0, 4)))
        return Arrangement([o.pose.position for o in self.objects], [o.pose.quaternion for o in self.objects])

    def with_arrangement(self, arrangement: Arrangement) -> Scene:
        """A copy whose object poses are ``arrangement``."""
        if len(arrangement) != len(self.objects):
            raise ValueError(f"arrangement has {len(arrangement)} poses, scene has {len(self.objects)} objects")
        objs = [replace(o, pose=arrangement.pose(i)) for i, o in enumerate(self.objects)]
        return replace(self, objects=objs)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the scene file (see :func:`save_scene`); returns its path."""
        return save_scene(self, path)

    @staticmethod
    def load(path: str | os.PathLike) -> Scene:
        """Read a scene file (see :func:`load_scene`)."""
        return load_scene(path)


# ----------------------------------------------------------------------------- OBJ meshes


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
