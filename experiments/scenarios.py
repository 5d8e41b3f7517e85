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
    Category("mug", "cylinder", (0.04, 0.05), 0.3, 0.6, 2, (0.2, 0.5, 0.3, 1)),
    Category("glass bottle", "cylinder", (0.035, 0.11), 0.5, 0.4, 3, (0.3, 0.75, 0.5, 0.8)),
    Category("wine glass", "cylinder", (0.035, 0.08), 0.15, 0.4, 3, (0.85, 0.9, 0.95, 0.6)),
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


# ----------------------------------------------------------------------------- families

TARGET_LABELS = ("mug", "soda can", "plastic bottle", "cardboard box")


def _place(rng, objects, placed, cat, region, gap, name, support_z, tries=400):
    """Rejection-sample one object of ``cat`` in ``region`` = (x0, x1, y0, y1) keeping ``gap`` to the others."""
    r = footprint_radius(cat)
    for _ in range(tries):
        x, y = rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])
        if all(np.hypot(x - px, y - py) >= r + pr + gap for px, py, pr in placed):
            placed.append((x, y, r))
            objects.append(make_object(name, cat, x, y, float(rng.uniform(-np.pi, np.pi)), support_z))
            return True
    return False


def tabletop_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Tabletop family: 8-14 objects packed around a target so that reaching it needs contact.

    The target sits mid-table; three to five objects stand in the corridor between the robot
    and the target, the rest fill the table around them with 0.5-2 cm gaps, so pushes cascade.
    The goal is a pre-grasp pose at the target (approach from the robot's side).
    """
    rng = np.random.default_rng(10_000 + seed)
    n = int(rng.integers(8, 15)) if n_objects is None else n_objects
    objects: list[MovableObject] = []
    placed: list[tuple[float, float, float]] = []
    tcat = category(TARGET_LABELS[int(rng.integers(len(TARGET_LABELS)))])
    tx, ty = rng.uniform(0.62, 0.68), rng.uniform(-0.08, 0.08)
    placed.append((tx, ty, footprint_radius(tcat)))
    objects.append(make_object("target_" + tcat.label.replace(" ", "_"), tcat, tx, ty, float(rng.uniform(-np.pi, np.pi))))
    n_front = min(n - 1, int(rng.integers(3, 6)))
    k = 0
    while len(objects) < 1 + n_front and k < 200:
        k += 1
        cat = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
        _place(rng, objects, placed, cat, (tx - 0.26, tx - 0.07, ty - 0.09, ty + 0.09), float(rng.uniform(0.005, 0.02)), f"{cat.label.replace(' ', '_')}_{len(objects)}", TABLE_TOP_Z)
    k = 0
    while len(objects) < n and k < 2000:
        k += 1
        cat = CATEGORIES[int(rng.integers(len(CATEGORIES)))]
        _place(rng, objects, placed, cat, (0.40, 0.80, -0.24, 0.24), float(rng.uniform(0.005, 0.02)), f"{cat.label.replace(' ', '_')}_{len(objects)}", TABLE_TOP_Z)
    return Scene(
        name=f"tabletop-{seed}",
        statics=table_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "tabletop", "seed": seed},
    )


SHELF_BOARD_Z = 0.30  # top surface of the board the objects stand on
SHELF_FRONT_X = 0.56
SHELF_BACK_X = 0.88
SHELF_HALF_WIDTH = 0.40
SHELF_CLEAR_HEIGHT = 0.34  # board to the board above


def shelf_statics() -> list[StaticObstacle]:
    wood = (0.62, 0.48, 0.33, 1.0)
    cx = 0.5 * (SHELF_FRONT_X + SHELF_BACK_X)
    hx = 0.5 * (SHELF_BACK_X - SHELF_FRONT_X)
    top_z = SHELF_BOARD_Z + SHELF_CLEAR_HEIGHT
    return [
        StaticObstacle("shelf_cabinet", [Shape.box((hx, SHELF_HALF_WIDTH, 0.5 * SHELF_BOARD_Z))], Pose.of((cx, 0.0, 0.5 * SHELF_BOARD_Z)), rgba=wood),
        StaticObstacle("shelf_board_upper", [Shape.box((hx, SHELF_HALF_WIDTH, 0.01))], Pose.of((cx, 0.0, top_z + 0.01)), rgba=wood),
        StaticObstacle("shelf_back", [Shape.box((0.01, SHELF_HALF_WIDTH, 0.5 * top_z + 0.01))], Pose.of((SHELF_BACK_X + 0.01, 0.0, 0.5 * top_z + 0.01)), rgba=wood),
        StaticObstacle("shelf_side_left", [Shape.box((hx, 0.01, 0.5 * top_z + 0.01))], Pose.of((cx, SHELF_HALF_WIDTH + 0.01, 0.5 * top_z + 0.01)), rgba=wood),
        StaticObstacle("shelf_side_right", [Shape.box((hx, 0.01, 0.5 * top_z + 0.01))], Pose.of((cx, -SHELF_HALF_WIDTH - 0.01, 0.5 * top_z + 0.01)), rgba=wood),
    ]


SHELF_CATEGORIES = ("cardboard box", "sponge", "plastic bottle", "soda can", "mug", "glass bottle", "wine glass", "bowl")


def shelf_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Shelf family: a shelf with boards (static), objects on one board, the target at the back.

    Two to four objects stand in front of the target, the rest fill the board; reaching the
    target's pre-grasp pose goes through the front objects.
    """
    rng = np.random.default_rng(20_000 + seed)
    n = int(rng.integers(5, 9)) if n_objects is None else n_objects
    objects: list[MovableObject] = []
    placed: list[tuple[float, float, float]] = []
    tcat = category(("soda can", "plastic bottle", "mug")[int(rng.integers(3))])
    tx, ty = SHELF_BACK_X - 0.07, rng.uniform(-0.12, 0.12)
    placed.append((tx, ty, footprint_radius(tcat)))
    objects.append(make_object("target_" + tcat.label.replace(" ", "_"), tcat, tx, ty, 0.0, SHELF_BOARD_Z))
    n_front = min(n - 1, int(rng.integers(2, 5)))
    k = 0
    while len(objects) < 1 + n_front and k < 300:
        k += 1
        cat = category(SHELF_CATEGORIES[int(rng.integers(len(SHELF_CATEGORIES)))])
        _place(rng, objects, placed, cat, (SHELF_FRONT_X + 0.05, tx - 0.08, ty - 0.07, ty + 0.07), float(rng.uniform(0.005, 0.02)), f"{cat.label.replace(' ', '_')}_{len(objects)}", SHELF_BOARD_Z)
    k = 0
    while len(objects) < n and k < 2000:
        k += 1
        cat = category(SHELF_CATEGORIES[int(rng.integers(len(SHELF_CATEGORIES)))])
        _place(rng, objects, placed, cat, (SHELF_FRONT_X + 0.05, SHELF_BACK_X - 0.05, -SHELF_HALF_WIDTH + 0.06, SHELF_HALF_WIDTH - 0.06), float(rng.uniform(0.005, 0.02)), f"{cat.label.replace(' ', '_')}_{len(objects)}", SHELF_BOARD_Z)
    return Scene(
        name=f"shelf-{seed}",
        statics=shelf_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, SHELF_BOARD_Z - 0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "shelf", "seed": seed},
    )


FAMILIES = {"tabletop": tabletop_instance, "shelf": shelf_instance}
