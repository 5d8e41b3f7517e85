"""Goal resolution: a scene's Goal -> collision-free goal configurations of the arm.

- ``joints``: the configuration as given (checked against limits and statics).
- ``pose``: IK of the TCP pose (world frame) with several seeds; only collision-free solutions.
- ``object``: a pre-grasp TCP pose at the target object, then IK. The pre-grasp approaches
  horizontally from the robot's side: the approach direction a is the horizontal direction
  from the robot base to the object, rotated by a few yaw offsets; the TCP sits at the
  object's mid-height, ``standoff`` metres in front of the object's surface along a (the
  surface is the object's extreme point along -a, from ``Shape.local_vertices``: exact for
  boxes, a 24-gon for cylinders, i.e. within 0.4 mm for a 4 cm radius). By default the
  fingers close horizontally, so the opening between them is a vertical slot (a side grasp
  of an upright object); with the fingers closing vertically the hand is ~20 cm tall and hits
  the table for most objects, so that orientation only comes after. When the hand would hit
  a static at that height (a low object on a table), higher TCP heights are tried. Candidate
  poses whose hand alone already collides are dropped before any IK.

Movable objects are ignored (soft): only statics and self-collision are checked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from casco_robot.errors import IKError
from casco_robot.robot import IKOptions, Robot, default_robot
from casco_robot.scene import Scene

if TYPE_CHECKING:
    from planning.collision import StaticCollisionChecker


class GoalError(IKError):
    """The scene's goal cannot be turned into a collision-free goal configuration (names the goal and why)."""


@dataclass
class GoalOptions:
    """How goals are resolved.

    max_solutions: goal configurations kept in total (distinct IK solutions).
    per_pose: IK solutions kept per candidate TCP pose.
    region: the goal is a region of pre-grasps: solutions are collected over the candidate
        poses until ``max_solutions`` (one approach yaw after another, each its own goal vertex,
        any of them ends the search); False stops at the first reachable pose.
    yaw_offsets: approach yaws (rad) tried around the base-to-object direction, in order.
    height_offsets: TCP heights (m) above the object's mid-height tried, in order.
    finger_axes: direction the fingers close along ("horizontal": vertical slot; "vertical"), in order.
    ik_seeds: random IK restarts per pose (after the start configuration and Q_HOME).
    rng_seed: seed of the random IK restarts.
    """

    max_solutions: int = 6
    per_pose: int = 1
    region: bool = True
    yaw_offsets: tuple[float, ...] = (0.0, 0.35, -0.35, 0.7, -0.7, 1.05, -1.05)
    height_offsets: tuple[float, ...] = (0.0, 0.03, 0.06)
    finger_axes: tuple[str, ...] = ("horizontal", "vertical")
    ik_seeds: int = 12
    rng_seed: int = 0
    min_clearance: float = 0.01  # m; goal configurations this close to statics are hard to connect


@dataclass
class GoalConfigs:
    """Resolved goal: configurations (m,7) and, for pose/object goals, the TCP pose (m,4,4, base frame) each reaches."""

    configs: np.ndarray
    tcp_poses: np.ndarray | None = None


def pregrasp_poses(scene: Scene, target: str, standoff: float, options: GoalOptions | None = None) -> list[np.ndarray]:
    """Candidate pre-grasp TCP poses (4x4, robot base frame) for ``target``, in order of preference."""
    opt = options or GoalOptions()
    try:
        obj = scene.objects[scene.object_index(target)]
    except (KeyError, ValueError, IndexError) as e:
        raise GoalError(
            f"goal target '{target}' is not an object of scene '{scene.name}' (objects: {list(scene.object_names)})"
        ) from e
    T_base_inv = np.linalg.inv(scene.robot_base.matrix())
    T_obj = T_base_inv @ obj.pose.matrix()
    verts = obj.local_vertices() @ T_obj[:3, :3].T + T_obj[:3, 3]  # object points in the base frame
    lo, hi = verts.min(0), verts.max(0)
    center = T_obj[:3, 3]
    mid_z = 0.5 * (lo[2] + hi[2])
    yaw0 = float(np.arctan2(center[1], center[0]))
    poses = []
    for axis in opt.finger_axes:
        if axis not in ("horizontal", "vertical"):
            raise GoalError(f"finger axis {axis!r} is neither 'horizontal' nor 'vertical'")
        poses += _pregrasp_family(center, verts, mid_z, yaw0, standoff, axis, opt)
    return poses


def _pregrasp_family(
    center: np.ndarray,
    verts: np.ndarray,
    mid_z: float,
    yaw0: float,
    standoff: float,
    axis: str,
    opt: GoalOptions,
) -> list[np.ndarray]:
    """The pre-grasp TCP poses around ``center`` (object points ``verts``, base frame) for one finger
    ``axis``, over the height and yaw offsets of ``opt``, ``standoff`` in front of the object's surface."""
    poses = []
    for dz in opt.height_offsets:
        for dyaw in opt.yaw_offsets:
            a = np.array([np.cos(yaw0 + dyaw), np.sin(yaw0 + dyaw), 0.0])  # approach direction = TCP z axis
            surface = float(np.max((verts - center) @ -a))  # extent of the object towards the robot
            p = center - a * (surface + standoff)
            p[2] = mid_z + dz
            y = (
                np.array([-a[1], a[0], 0.0]) if axis == "horizontal" else np.array([0.0, 0.0, 1.0])
            )  # finger motion axis
            x = np.cross(y, a)
            T = np.eye(4)
            T[:3, :3] = np.stack([x, y, a], axis=1)
            T[:3, 3] = p
            poses.append(T)
    return poses


def _ik_goal(
    robot: Robot,
    checker: StaticCollisionChecker,
    targets: list[np.ndarray],
    seeds: list[np.ndarray],
    opt: GoalOptions,
    what: str,
) -> GoalConfigs:
    """Collision-free IK solutions for the TCP poses ``targets`` in order of preference (``what`` names
    the goal in errors)."""
    ik_opt = IKOptions(seeds=opt.ik_seeds, rng_seed=opt.rng_seed)
    configs: list[np.ndarray] = []
    poses: list[np.ndarray] = []
    failures: list[str] = []
    screened = [
        T for T in targets if checker.hand_clearance(T) > opt.min_clearance
    ]  # the hand alone already collides: skip IK
    if not screened:
        raise GoalError(
            f"{what}: at every one of {len(targets)} candidate TCP poses the hand itself collides with a static obstacle"
        )

    def accept(q: np.ndarray) -> bool:
        return bool(checker.clearance(q)[0] > opt.min_clearance) and robot.within_limits(q)

    for T in screened:
        for q in robot.ik_solutions(T, seeds=seeds, options=ik_opt, accept=accept, max_solutions=opt.per_pose):
            if any(np.linalg.norm(q - c) < 1e-2 for c in configs):
                continue
            configs.append(q)
            poses.append(T)
            if len(configs) >= opt.max_solutions:
                break
        else:
            failures.append(getattr(robot, "_last_ik_failure", "no solution"))
        if len(configs) >= opt.max_solutions:
            break
        if not opt.region and configs and len(configs) >= opt.per_pose:
            break  # a single pre-grasp: the most preferred reachable pose is enough
    if not configs:
        raise GoalError(
            f"{what}: no collision-free IK solution for any of {len(screened)} candidate TCP poses; first failure: {failures[0] if failures else '?'}"
        )
    return GoalConfigs(np.array(configs), np.array(poses))


def resolve_goal(
    scene: Scene,
    robot: Robot | None = None,
    checker: StaticCollisionChecker | None = None,
    options: GoalOptions | None = None,
) -> GoalConfigs:
    """Collision-free goal configurations for ``scene.goal`` (raises GoalError when there are none).

    ``checker`` is a planning.collision.StaticCollisionChecker of the scene (built when omitted).
    """
    from planning.collision import StaticCollisionChecker

    robot = robot or default_robot()
    checker = checker or StaticCollisionChecker(scene, robot)
    opt = options or GoalOptions()
    g = scene.goal
    q_start = np.asarray(scene.q_start, dtype=float)
    if g.kind == "joints":
        q = np.asarray(g.q, dtype=float)
        if q.shape != (7,):
            raise GoalError(f"joint goal has {q.size} values, expected 7")
        if not robot.within_limits(q):
            raise GoalError(f"joint goal {np.round(q, 4).tolist()} is outside the joint limits")
        if not checker.is_free(q):
            raise GoalError(f"joint goal {np.round(q, 4).tolist()} collides with a static obstacle or itself")
        return GoalConfigs(q[None].copy(), None)
    if g.kind == "pose":
        if g.pose is None:
            raise GoalError("pose goal without a pose")
        T = np.linalg.inv(scene.robot_base.matrix()) @ g.pose.matrix()
        return _ik_goal(robot, checker, [T], [q_start], opt, f"pose goal at {np.round(g.pose.p, 4).tolist()}")
    if g.kind == "object":
        if g.target is None:
            raise GoalError("object goal without a target")
        targets = pregrasp_poses(scene, g.target, g.standoff, opt)
        return _ik_goal(
            robot, checker, targets, [q_start], opt, f"pre-grasp of object '{g.target}' (standoff {g.standoff} m)"
        )
    raise GoalError(f"unknown goal kind {g.kind!r} (expected joints, pose or object)")
