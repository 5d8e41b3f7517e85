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

    found = penetrations(scene)
    where = source or f"scene '{scene.name}'"
    bad = [p for p in found if max(p.depth, p.below_top or 0.0) > refuse_above]
    if bad:
        raise ImplausibleSceneError(
            f"{where}: physically impossible start: {'; '.join(p.describe() for p in bad)} "
            f"(overlaps above {refuse_above * 100:.0f} cm are refused)"
        )
    if found:
        msg = f"{where}: overlapping bodies (below the {refuse_above * 100:.0f} cm refusal tolerance; the simulator will push them apart): {'; '.join(p.describe() for p in found)}"
        if warn is None:
            warnings.warn(msg, ImplausibleSceneWarning, stacklevel=2)
        else:
            warn(msg)
    return found


class ImplausibleSceneWarning(UserWarning):
    """A scene's bodies overlap a little (below the refusal tolerance)."""
