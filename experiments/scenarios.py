"""Seeded scenario families. ``tabletop`` is also the embedded default scene of ``casco-robot demo``.

Object categories carry realistic sizes, masses, frictions and a default risk level (the one
the shipped label table gives the same label).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casco_robot.geometry import yaw_quat
from casco_robot.robot import Q_HOME
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace


@dataclass(frozen=True)
class Category:
    label: str
    kind: str  # "box" or "cylinder"
    size: tuple[float, ...]  # box half extents, or (radius, half height)
    mass: float  # kg
    friction: float
    risk_level: int
    rgba: tuple[float, float, float, float]


CATEGORIES: tuple[Category, ...] = (
    Category("cardboard box", "box", (0.04, 0.035, 0.05), 0.15, 0.6, 0, (0.72, 0.55, 0.35, 1)),
    Category("sponge", "box", (0.045, 0.03, 0.02), 0.02, 0.9, 0, (0.95, 0.85, 0.2, 1)),
    Category("plastic bottle", "cylinder", (0.03, 0.09), 0.3, 0.5, 1, (0.3, 0.6, 0.95, 1)),
    Category("book", "box", (0.07, 0.05, 0.02), 0.4, 0.5, 1, (0.55, 0.15, 0.2, 1)),
    Category("soda can", "cylinder", (0.033, 0.06), 0.35, 0.5, 2, (0.85, 0.1, 0.1, 1)),
    Category("bowl", "cylinder", (0.06, 0.03), 0.3, 0.6, 2, (0.95, 0.95, 0.9, 1)),
    Category("mug", "cylinder", (0.04, 0.05), 0.3, 0.6, 3, (0.2, 0.5, 0.3, 1)),
    Category("glass bottle", "cylinder", (0.035, 0.11), 0.5, 0.4, 3, (0.3, 0.75, 0.5, 0.8)),
    Category("wine glass", "cylinder", (0.035, 0.08), 0.15, 0.4, 4, (0.85, 0.9, 0.95, 0.6)),
)

TABLE_TOP_Z = 0.0


def category(label: str) -> Category:
    for c in CATEGORIES:
        if c.label == label:
            return c
    raise KeyError(f"unknown category {label!r}; known: {[c.label for c in CATEGORIES]}")


def make_object(name: str, cat: Category, x: float, y: float, yaw: float = 0.0, support_z: float = TABLE_TOP_Z) -> MovableObject:
    half_h = cat.size[2] if cat.kind == "box" else cat.size[1]
    shape = Shape.box(cat.size) if cat.kind == "box" else Shape.cylinder(cat.size[0], cat.size[1])
    return MovableObject(
        name=name,
        label=cat.label,
        shapes=[shape],
        pose=Pose.of((x, y, support_z + half_h), yaw_quat(yaw)),
        mass=cat.mass,
        friction=cat.friction,
        risk_level=cat.risk_level,
        rgba=cat.rgba,
    )


def footprint_radius(cat: Category) -> float:
    return float(np.hypot(cat.size[0], cat.size[1])) if cat.kind == "box" else cat.size[0]


def table_statics() -> list[StaticObstacle]:
    return [StaticObstacle("table", [Shape.box((0.35, 0.5, 0.025))], Pose.of((0.6, 0.0, TABLE_TOP_Z - 0.025)), friction=0.8, rgba=(0.55, 0.45, 0.35, 1))]


def tabletop(seed: int = 0, n_objects: int = 10, gap: float = 0.01) -> Scene:
    """A table in front of the Panda with ``n_objects`` objects in a cluster (gaps of about ``gap`` m).

    Objects are placed by seeded rejection sampling in the region x in [0.4, 0.75], y in
    [-0.25, 0.25] so that neighbours sit close enough for pushes to cascade.
    """
    rng = np.random.default_rng(seed)
    objects: list[MovableObject] = []
    placed: list[tuple[float, float, float]] = []
    attempts = 0
    while len(objects) < n_objects:
        attempts += 1
        if attempts > 20000:
            raise RuntimeError(f"could not place {n_objects} objects (seed {seed}); lower n_objects or gap")
        cat = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
        r = footprint_radius(cat)
        x, y = rng.uniform(0.4, 0.75), rng.uniform(-0.25, 0.25)
        if any(np.hypot(x - px, y - py) < r + pr + gap for px, py, pr in placed):
            continue
        placed.append((x, y, r))
        objects.append(make_object(f"{cat.label.replace(' ', '_')}_{len(objects)}", cat, x, y, float(rng.uniform(-np.pi, np.pi))))
    return Scene(
        name=f"tabletop-{seed}",
        statics=table_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "tabletop", "seed": seed},
    )
