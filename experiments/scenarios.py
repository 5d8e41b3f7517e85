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
#
# Both families build the same kind of layout around a target: a *front ring* of objects just
# in front of the target as seen from the robot (the pre-grasp approaches horizontally from the
# robot's side, within +-40 deg of the base-to-target direction, so the hand at the goal
# overlaps the ring), a *corridor* of objects further towards the robot, and a fill. Front-ring
# objects are at least as tall as the target's mid-height plus 3 cm, so the hand cannot pass
# over them. Gaps are 0.5-1.5 cm, so pushed objects push their neighbours (cascades).

TARGET_LABELS = ("mug", "soda can", "plastic bottle", "cardboard box")
# Off the approach axis: an object straight in front would sit between the open fingers and be
# jammed against the target by the palm (a "blocked" failure), not pushed aside.
RING_ANGLES = (0.9, -0.9)  # rad around the target-to-base direction


def _half_height(cat: Category) -> float:
    return cat.size[2] if cat.kind == "box" else cat.size[1]


def _free(placed, x: float, y: float, r: float, gap: float) -> bool:
    return all(np.hypot(x - px, y - py) >= r + pr + gap for px, py, pr in placed)


def _name(cat: Category, i: int) -> str:
    return f"{cat.label.replace(' ', '_')}_{i}"


def _place(rng, objects, placed, cat, region, gap, name, support_z, tries=400):
    """Rejection-sample one object of ``cat`` in ``region`` = (x0, x1, y0, y1) keeping ``gap`` to the others."""
    r = footprint_radius(cat)
    for _ in range(tries):
        x, y = rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])
        if _free(placed, x, y, r, gap):
            placed.append((x, y, r))
            objects.append(make_object(name, cat, x, y, float(rng.uniform(-np.pi, np.pi)), support_z))
            return True
    return False


def _clutter_around(rng, target: Category, tx: float, ty: float, n: int, cats: tuple[Category, ...], support_z: float,
                    corridor: tuple[float, float], fill_region: tuple[float, float, float, float], max_height: float) -> list[MovableObject]:
    """Target, front ring, corridor and fill (see the comment above); returns the objects, target first."""
    objects: list[MovableObject] = []
    rt = footprint_radius(target)
    placed = [(tx, ty, rt)]
    objects.append(make_object("target_" + target.label.replace(" ", "_"), target, tx, ty, float(rng.uniform(-np.pi, np.pi)), support_z))
    phi0 = float(np.arctan2(-ty, -tx))  # target -> robot base
    tall = [c for c in cats if 2 * _half_height(c) >= _half_height(target) + 0.03 and 2 * _half_height(c) <= max_height]
    n_ring = min(n - 1, len(RING_ANGLES))
    for k in range(n_ring):
        for _ in range(50):
            cat = tall[int(rng.integers(len(tall)))] if k < 2 else cats[int(rng.integers(len(cats)))]
            r, gap = footprint_radius(cat), float(rng.uniform(0.005, 0.015))
            a = phi0 + RING_ANGLES[k] + float(rng.uniform(-0.12, 0.12))
            d = rt + r + gap + 0.002
            x, y = tx + d * np.cos(a), ty + d * np.sin(a)
            if _free(placed, x, y, r, 0.004) and fill_region[0] <= x <= fill_region[1] and fill_region[2] <= y <= fill_region[3]:
                placed.append((x, y, r))
                objects.append(make_object(_name(cat, len(objects)), cat, x, y, float(rng.uniform(-np.pi, np.pi)), support_z))
                break
    # Corridor: between the ring and the robot, along the approach direction.
    n_corr = min(n - len(objects), int(rng.integers(3, 6)))
    ux, uy = np.cos(phi0), np.sin(phi0)
    goal_n = len(objects) + n_corr
    for _ in range(300):
        if len(objects) >= goal_n:
            break
        cat = cats[int(rng.integers(len(cats)))]
        r, gap = footprint_radius(cat), float(rng.uniform(0.005, 0.015))
        s, t = rng.uniform(*corridor), rng.uniform(-0.09, 0.09)
        x, y = tx + s * ux - t * uy, ty + s * uy + t * ux
        if _free(placed, x, y, r, gap) and fill_region[0] <= x <= fill_region[1] and fill_region[2] <= y <= fill_region[3]:
            placed.append((x, y, r))
            objects.append(make_object(_name(cat, len(objects)), cat, x, y, float(rng.uniform(-np.pi, np.pi)), support_z))
    for _ in range(3000):
        if len(objects) >= n:
            break
        cat = cats[int(rng.integers(len(cats)))]
        _place(rng, objects, placed, cat, fill_region, float(rng.uniform(0.005, 0.015)), _name(cat, len(objects)), support_z, tries=1)
    return objects


def tabletop_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Tabletop family: 8-14 objects packed around a target so that reaching it needs contact.

    The target sits mid-table; a front ring and a corridor stand between it and the robot, the
    rest fills the table around them with 0.5-1.5 cm gaps, so pushes cascade. The goal is a
    pre-grasp pose at the target (approach from the robot's side, 2 cm standoff).
    """
    rng = np.random.default_rng(10_000 + seed)
    n = int(rng.integers(8, 15)) if n_objects is None else int(n_objects)
    if n < 1:
        raise ValueError(f"n_objects must be >= 1, got {n_objects}")
    tcat = category(TARGET_LABELS[int(rng.integers(len(TARGET_LABELS)))])
    tx, ty = rng.uniform(0.62, 0.68), rng.uniform(-0.08, 0.08)
    objects = _clutter_around(rng, tcat, tx, ty, n, CATEGORIES, TABLE_TOP_Z, (0.07, 0.26), (0.38, 0.85, -0.26, 0.26), 1.0)
    return Scene(
        name=f"tabletop-{seed}",
        statics=table_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "tabletop", "seed": seed},
    )


# Shelf: open front towards the robot (base at the origin, x forward), four boards, two side
# walls and a back wall, all static; the objects stand on the second board.
SHELF_FRONT_X = 0.45  # m, front edge of the boards
SHELF_DEPTH = 0.32
SHELF_BACK_X = SHELF_FRONT_X + SHELF_DEPTH
SHELF_HALF_WIDTH = 0.40
BOARD_THICKNESS = 0.02
BOARD_TOPS = (0.05, 0.40, 0.75, 1.10)  # m, z of each board's top face
SHELF_BOARD_Z = BOARD_TOPS[1]  # the board the objects stand on
WALL_THICKNESS = 0.02
SHELF_CATEGORIES = tuple(c for c in CATEGORIES if 2 * _half_height(c) < BOARD_TOPS[2] - BOARD_THICKNESS - BOARD_TOPS[1] - 0.03)


def shelf_statics() -> list[StaticObstacle]:
    """Boards, two side walls and a back wall as static boxes of one obstacle."""
    cx = SHELF_FRONT_X + SHELF_DEPTH / 2
    half = (SHELF_DEPTH / 2, SHELF_HALF_WIDTH, BOARD_THICKNESS / 2)
    shapes = [Shape.box(half, Pose.of((0.0, 0.0, top - BOARD_THICKNESS / 2))) for top in BOARD_TOPS]
    z0, z1 = BOARD_TOPS[0] - BOARD_THICKNESS, BOARD_TOPS[-1]
    zc, hz = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    for side in (-1.0, 1.0):
        shapes.append(Shape.box((SHELF_DEPTH / 2, WALL_THICKNESS / 2, hz), Pose.of((0.0, side * (SHELF_HALF_WIDTH + WALL_THICKNESS / 2), zc))))
    shapes.append(Shape.box((WALL_THICKNESS / 2, SHELF_HALF_WIDTH + WALL_THICKNESS, hz), Pose.of((SHELF_DEPTH / 2 + WALL_THICKNESS / 2, 0.0, zc))))
    return [StaticObstacle("shelf", shapes, Pose.of((cx, 0.0, 0.0)), friction=0.7, rgba=(0.6, 0.45, 0.3, 1))]


def shelf_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Shelf family: a shelf with static boards, 6-9 objects on one board, the target at the back.

    The target stands near the back wall; the front ring and corridor between it and the open
    front are what the arm reaches through; the rest fills the board.
    """
    rng = np.random.default_rng(20_000 + seed)
    n = int(rng.integers(6, 10)) if n_objects is None else int(n_objects)
    if n < 1:
        raise ValueError(f"n_objects must be >= 1, got {n_objects}")
    tcat = category(("soda can", "plastic bottle", "mug")[int(rng.integers(3))])
    tx, ty = SHELF_BACK_X - footprint_radius(tcat) - 0.03, float(rng.uniform(-0.10, 0.10))
    region = (SHELF_FRONT_X + 0.05, SHELF_BACK_X - 0.04, -SHELF_HALF_WIDTH + 0.06, SHELF_HALF_WIDTH - 0.06)
    height = BOARD_TOPS[2] - BOARD_THICKNESS - BOARD_TOPS[1] - 0.03
    objects = _clutter_around(rng, tcat, tx, ty, n, SHELF_CATEGORIES, SHELF_BOARD_Z, (0.07, 0.22), region, height)
    return Scene(
        name=f"shelf-{seed}",
        statics=shelf_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "shelf", "seed": seed},
    )


FAMILIES = {"tabletop": tabletop_instance, "shelf": shelf_instance}
