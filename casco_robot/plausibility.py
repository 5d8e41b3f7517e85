"""Physical plausibility of a scene's start: bodies that overlap (MuJoCo's own collision detection
on the geoms the rollouts simulate). Apart from scene.py because it needs the World of a scene."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from casco_robot.errors import ImplausibleSceneError
from casco_robot.scene import MovableObject, Pose, Scene, StaticObstacle
from casco_robot.world import World

# A perceived or hand-written scene may put a part a little into the table or into a neighbour
# (depth noise, a rounded pose): the simulator resolves that by a small push at the first step.
# Beyond a centimetre the first step is an explosion, not a push, and every rollout inherits it.
PENETRATION_IGNORE = 1e-3  # m: below this, resting contact as the simulator itself leaves it
PENETRATION_REFUSE = 1e-2  # m: above this, the scene is refused
# An object at rest stands on something: a static's or another object's top within this of its
# lowest point, under its footprint. A floating object falls at the first step of every rollout.
SUPPORT_GAP = 1e-2  # m
# Coordinates beyond this (m) are not a tabletop: wrong units, a corrupted file or a failed fit.
ABSURD_COORDINATE = 1e3  # m
PERCEPTION_HINT = (
    "a perceived scene looks like this when the depth or the camera extrinsics are off in height; "
    "check the calibration, or fix the pose in the scene file"
)


@dataclass(frozen=True)
class Penetration:
    """Two bodies that overlap in the scene's start arrangement, and by how much.

    ``depth`` is the penetration depth proper: the shortest translation that separates them
    (m). Sinking into a thin support, that can be the way out through the bottom, so for a
    static below the object ``below_top`` also says how far the object's lowest point is under
    the static's top surface (m; None when the object does not stand over it)."""

    a: str  # a movable object's name
    b: str  # another movable object's or a static obstacle's name
    depth: float
    below_top: float | None = None

    def describe(self) -> str:
        """One line naming the two bodies and how deep they overlap (cm)."""
        extra = f", its bottom {self.below_top * 100:.1f} cm below the top of '{self.b}'" if self.below_top else ""
        return f"'{self.a}' is {self.depth * 100:.1f} cm into '{self.b}'{extra}"


def _world_points(points: np.ndarray, pose: Pose) -> np.ndarray:
    T = pose.matrix()
    return points @ T[:3, :3].T + T[:3, 3]


def _below_top(obj: MovableObject, static: StaticObstacle) -> float | None:
    """How far ``obj``'s lowest point is under the top of a part of ``static`` it stands over and reaches into."""
    o = _world_points(obj.local_vertices(), obj.pose)
    c, bottom, top = obj.pose.p, o[:, 2].min(), o[:, 2].max()
    best = None
    for sh in static.shapes:
        w = _world_points(sh.local_vertices(), static.pose)
        lo, hi = w.min(axis=0), w.max(axis=0)
        if lo[0] <= c[0] <= hi[0] and lo[1] <= c[1] <= hi[1] and bottom < hi[2] and top > lo[2]:
            best = max(best or 0.0, float(hi[2] - bottom))
    return best


def penetrations(scene: Scene, min_depth: float = PENETRATION_IGNORE) -> list[Penetration]:
    """Pairs (object, object) and (object, static) whose shapes overlap deeper than ``min_depth``,
    deepest first; each pair once, at its deepest contact. Uses MuJoCo's own collision detection
    (the same geoms the rollouts simulate) on the start arrangement; the robot is left out."""
    import mujoco

    if not scene.objects:
        return []
    world = World(scene)
    m = world.model
    d = world.make_data()
    world.reset(d, np.asarray(scene.q_start, dtype=float), scene.arrangement())
    mujoco.mj_forward(m, d)
    statics_by_body = {}
    for st in scene.statics:
        statics_by_body[m.body(f"static:{st.name}").id] = st.name
    deepest: dict[tuple[str, str], float] = {}
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        if world.geom_is_robot[g1] or world.geom_is_robot[g2] or -c.dist <= min_depth:
            continue
        names = []
        for g in (g1, g2):
            k = world.geom_object[g]
            names.append(
                scene.objects[k].name if k >= 0 else statics_by_body.get(int(m.geom_bodyid[g]), m.geom(g).name)
            )
        if names[0] == names[1]:
            continue
        if world.geom_object[g1] < 0:  # the movable object first
            names.reverse()
        key = (names[0], names[1])
        deepest[key] = max(deepest.get(key, 0.0), float(-c.dist))
    statics = {st.name: st for st in scene.statics}
    out = []
    for (a, b), dep in deepest.items():
        below = _below_top(scene.objects[scene.object_index(a)], statics[b]) if b in statics else None
        out.append(Penetration(a, b, dep, below))
    return sorted(out, key=lambda p: -max(p.depth, p.below_top or 0.0))


def check_plausible(
    scene: Scene,
    source: str | None = None,
    refuse_above: float = PENETRATION_REFUSE,
    warn: Callable[[str], object] | None = None,
) -> list[Penetration]:
    """Refuse a scene whose bodies overlap by more than ``refuse_above`` (ImplausibleSceneError naming
    the objects and depths); report shallower overlaps through ``warn`` (default: ``warnings.warn``)."""
    import warnings

    where = source or f"scene '{scene.name}'"
    _refuse_if_not_at_rest(scene, where, coordinates_only=True)  # before MuJoCo sees 1e300
    found = penetrations(scene)
    bad = [p for p in found if max(p.depth, p.below_top or 0.0) > refuse_above]
    if bad:
        raise ImplausibleSceneError(
            f"{where}: physically impossible start: {'; '.join(p.describe() for p in bad)} "
            f"(overlaps above {refuse_above * 100:.0f} cm are refused)"
        )
    _refuse_if_not_at_rest(scene, where)
    if found:
        msg = f"{where}: overlapping bodies (below the {refuse_above * 100:.0f} cm refusal tolerance; the simulator will push them apart): {'; '.join(p.describe() for p in found)}"
        if warn is None:
            warnings.warn(msg, ImplausibleSceneWarning, stacklevel=2)
        else:
            warn(msg)
    return found


class ImplausibleSceneWarning(UserWarning):
    """A scene's bodies overlap a little (below the refusal tolerance)."""


def _world_boxes(scene: Scene, skip: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(body name, lower corner, upper corner) of every shape's world bounding box but ``skip``'s."""
    out = []
    bodies: list[MovableObject | StaticObstacle] = [*scene.statics, *scene.objects]
    for body in bodies:
        if body.name == skip:
            continue
        for sh in body.shapes:
            w = _world_points(sh.local_vertices(), body.pose)
            out.append((body.name, w.min(axis=0), w.max(axis=0)))
    return out


def _coordinate_problem(name: str, position: tuple[float, ...], scene: Scene, workspace: bool) -> str | None:
    p = np.asarray(position, dtype=float)
    shown = "(" + ", ".join(f"{v:.4g}" for v in p) + ")"
    if not np.all(np.isfinite(p)) or np.abs(p).max() > ABSURD_COORDINATE:
        return (
            f"'{name}' has non-finite or absurd coordinates {shown} m (beyond {ABSURD_COORDINATE:g} m: "
            "wrong units or a corrupted pose)"
        )
    if workspace and not scene.workspace.contains(p)[0]:
        lo, hi = scene.workspace.lower, scene.workspace.upper
        return f"'{name}' at {shown} m is outside the workspace {list(lo)}..{list(hi)}"
    return None


def _support_problem(scene: Scene, obj: MovableObject) -> str | None:
    """Why ``obj`` cannot rest where it is (nothing under it within SUPPORT_GAP, or its centre is not
    over what is under it), or None. Bounding boxes, so a part counts as support generously."""
    pts = _world_points(obj.local_vertices(), obj.pose)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    bottom = float(lo[2])
    centre = (lo[:2] + hi[:2]) / 2.0
    contacts, below = [], []
    for name, plo, phi in _world_boxes(scene, obj.name):
        a, b = np.maximum(lo[:2], plo[:2]), np.minimum(hi[:2], phi[:2])
        if np.any(a >= b):
            continue  # not under the object's footprint
        if plo[2] - SUPPORT_GAP <= bottom <= phi[2] + SUPPORT_GAP:
            contacts.append((name, a, b))
        elif phi[2] < bottom:
            below.append((float(bottom - phi[2]), name))
    if not contacts:
        if below:
            gap, name = min(below)
            under = f"the nearest surface below it, '{name}', is {gap * 100:.1f} cm lower"
        else:
            under = "there is nothing below it at all"
        return (
            f"'{obj.name}' is unsupported: nothing under it within {SUPPORT_GAP * 100:.0f} cm "
            f"(its bottom is at z = {bottom:.3f} m; {under})"
        )
    a = np.min([c[1] for c in contacts], axis=0)
    b = np.max([c[2] for c in contacts], axis=0)
    if np.any(centre < a - 1e-9) or np.any(centre > b + 1e-9):
        names = sorted({c[0] for c in contacts})
        return (
            f"'{obj.name}' would tip over: its centre ({centre[0]:.3f}, {centre[1]:.3f}) m is not over "
            f"what it stands on ({', '.join(repr(n) for n in names)})"
        )
    return None


def _refuse_if_not_at_rest(scene: Scene, where: str, coordinates_only: bool = False) -> None:
    """ImplausibleSceneError naming every object that cannot be at rest at the start: non-finite or
    absurd coordinates, and unless ``coordinates_only`` (the check before MuJoCo builds the scene)
    outside the workspace or unsupported."""
    problems = [
        q
        for q in (
            *(_coordinate_problem(st.name, st.pose.position, scene, False) for st in scene.statics),
            *(_coordinate_problem(o.name, o.pose.position, scene, not coordinates_only) for o in scene.objects),
        )
        if q
    ]
    if not problems and not coordinates_only:
        problems = [q for q in (_support_problem(scene, o) for o in scene.objects) if q]
    if problems:
        raise ImplausibleSceneError(f"{where}: not at rest: {'; '.join(problems)}; {PERCEPTION_HINT}")
