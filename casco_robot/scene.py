"""The shared scene model: statics, movable objects, arrangement, goal, and the scene file format
(read and written by :mod:`casco_robot.scene_file`).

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

from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import Any, Literal, SupportsFloat

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.geometry import normalize_quaternion, quat_angle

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


# ----------------------------------------------------------------------------- OBJ meshes
