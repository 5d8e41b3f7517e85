"""Seeded scenario families. ``tabletop`` is also the embedded default scene of ``casco-robot demo``.

Object categories carry realistic sizes, masses, frictions and a default risk level (the one
the shipped label table gives the same label).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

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
    # Categories of the benchmark families (the demo's tabletop() draws only from the ones above,
    # so its scenes stay what they were). Sizes and masses of common household items: a 12 cm
    # tissue box, a 330 g canned-food tin, a 1 l milk carton full, a closed 13" laptop lying flat,
    # a 250 ml glass of water, a pillar candle, a pill bottle, a 1 l bleach bottle. Frictions are
    # typical static coefficients of the material on wood / laminate (glass 0.4, ceramic 0.5,
    # coated cardboard 0.5-0.6, plastic 0.45, aluminium 0.35 with rubber feet taken as 0.6).
    Category("tissue box", "box", (0.06, 0.06, 0.065), 0.12, 0.55, 0, (0.9, 0.9, 0.95, 1)),
    Category("food can", "cylinder", (0.038, 0.055), 0.40, 0.45, 1, (0.7, 0.7, 0.72, 1)),
    Category("plastic cup", "cylinder", (0.04, 0.055), 0.02, 0.45, 1, (0.95, 0.6, 0.2, 1)),
    Category("milk carton", "box", (0.035, 0.035, 0.0975), 1.05, 0.5, 2, (0.95, 0.95, 0.95, 1)),
    Category("glass of water", "cylinder", (0.037, 0.06), 0.35, 0.4, 3, (0.7, 0.85, 1.0, 0.6)),
    Category("ceramic vase", "cylinder", (0.05, 0.1), 0.7, 0.5, 3, (0.25, 0.35, 0.7, 1)),
    Category("candle", "cylinder", (0.035, 0.05), 0.35, 0.5, 4, (0.98, 0.95, 0.85, 1)),
    Category("medicine bottle", "cylinder", (0.022, 0.04), 0.08, 0.45, 4, (0.9, 0.55, 0.15, 1)),
    Category("cleaning chemical", "cylinder", (0.045, 0.12), 1.1, 0.45, 4, (0.95, 0.95, 0.3, 1)),
    Category("laptop", "box", (0.16, 0.11, 0.01), 1.4, 0.6, 4, (0.6, 0.6, 0.65, 1)),
)
DEMO_CATEGORIES = CATEGORIES[:9]

TABLE_TOP_Z = 0.0


def category(label: str) -> Category:
    for c in CATEGORIES:
        if c.label == label:
            return c
    raise KeyError(f"unknown category {label!r}; known: {[c.label for c in CATEGORIES]}")


def make_object(
    name: str, cat: Category, x: float, y: float, yaw: float = 0.0, support_z: float = TABLE_TOP_Z
) -> MovableObject:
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
    return [
        StaticObstacle(
            "table",
            [Shape.box((0.35, 0.5, 0.025))],
            Pose.of((0.6, 0.0, TABLE_TOP_Z - 0.025)),
            friction=0.8,
            rgba=(0.55, 0.45, 0.35, 1),
        )
    ]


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
        cat = DEMO_CATEGORIES[int(rng.integers(len(DEMO_CATEGORIES)))]
        r = footprint_radius(cat)
        x, y = rng.uniform(0.4, 0.75), rng.uniform(-0.25, 0.25)
        if any(np.hypot(x - px, y - py) < r + pr + gap for px, py, pr in placed):
            continue
        placed.append((x, y, r))
        objects.append(
            make_object(f"{cat.label.replace(' ', '_')}_{len(objects)}", cat, x, y, float(rng.uniform(-np.pi, np.pi)))
        )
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
# Both benchmark families build one kind of layout around a target, made so that cascade
# reasoning has something to decide. The pre-grasp approaches horizontally from the robot's
# side (planning/goals.py), so the hand at the goal sweeps the two *ring* positions beside the
# target, at about +-0.9 rad around the target-to-base direction; approach yaws turned towards
# one side sweep mostly that side's ring object.
#
# - On the *cascade side* (left or right, drawn at random) the ring object is of level 0-1 and
#   a level 3-4 object stands 0.5-1.5 cm beyond it along the direction the hand pushes it
#   (outward from the approach axis, a little forward): pushing the cheap object drives it into
#   the expensive one.
# - On the *free side* the ring object is of level 1-2 with free space behind it.
# - One or two objects of level <= 2 stand in the corridor between the ring and the robot, and a
#   few fill objects (any category) stand elsewhere, all with 1-3 cm gaps.
#
# A direct-only planner sees the cheaper direct contact on the cascade side; the cascade it
# causes is what CaSCo accounts for. Ring objects reach at least 1 cm above the target's
# mid-height (the TCP height at the pre-grasp), so the hand touches them.

TARGET_LABELS = ("mug", "soda can", "plastic bottle", "cardboard box")
# Off the approach axis: an object straight in front would sit between the open fingers and be
# jammed against the target by the palm (a "blocked" failure), not pushed aside.
RING_ANGLE = 0.9  # rad around the target-to-base direction
GAP = (0.01, 0.03)  # m, surface gaps between neighbours
CASCADE_GAP = (0.005, 0.015)  # m, between the cascade side's ring object and the object behind it
FREE_BEHIND = 0.08  # m of free space kept behind the free side's ring object


def _half_height(cat: Category) -> float:
    return cat.size[2] if cat.kind == "box" else cat.size[1]


def _free(placed: Iterable[tuple[float, float, float]], x: float, y: float, r: float, gap: float) -> bool:
    return all(np.hypot(x - px, y - py) >= r + pr + gap for px, py, pr in placed)


def _name(cat: Category, i: int) -> str:
    return f"{cat.label.replace(' ', '_')}_{i}"


Region = tuple[float, float, float, float]  # x_min, x_max, y_min, y_max (m) of the support's usable area


def _inside(region: Region, x: float, y: float, r: float) -> bool:
    return region[0] + r <= x <= region[1] - r and region[2] + r <= y <= region[3] - r


class _Layout:
    """A layout being built around a target: the objects so far (target first), their footprints
    (x, y, radius), the space kept free of fill, and the one random stream every step draws from
    in turn (so the steps' order is part of every family's scenes)."""

    def __init__(
        self, rng: np.random.Generator, target: Category, tx: float, ty: float, support_z: float, region: Region
    ) -> None:
        self.rng = rng
        self.support_z = support_z
        self.region = region
        self.objects: list[MovableObject] = []
        self.placed: list[tuple[float, float, float]] = []
        self.reserved: list[tuple[float, float, float]] = []  # kept free of fill (the free side's space)
        self.tx, self.ty = tx, ty
        self.rt = footprint_radius(target)
        self.add(target, tx, ty, "target_" + target.label.replace(" ", "_"))
        self.phi0 = float(np.arctan2(-ty, -tx))  # target -> robot base
        self.w = np.array([np.cos(self.phi0), np.sin(self.phi0)])

    def add(self, cat: Category, x: float, y: float, name: str | None = None) -> MovableObject:
        self.placed.append((x, y, footprint_radius(cat)))
        yaw = float(self.rng.uniform(-np.pi, np.pi))
        o = make_object(name or _name(cat, len(self.objects)), cat, x, y, yaw, self.support_z)
        self.objects.append(o)
        return o

    def pick(self, pool: Sequence[Category]) -> Category:
        return pool[int(self.rng.integers(len(pool)))]

    def ring_spot(self, side: int, cat: Category) -> tuple[float, float, np.ndarray] | None:
        """A free ring position beside the target on ``side`` and the unit direction the hand pushes it."""
        rng, w = self.rng, self.w
        for _ in range(60):
            a = self.phi0 + side * (RING_ANGLE + float(rng.uniform(-0.12, 0.12)))
            d = self.rt + footprint_radius(cat) + float(rng.uniform(*GAP))
            x, y = self.tx + d * np.cos(a), self.ty + d * np.sin(a)
            if _free(self.placed, x, y, footprint_radius(cat), GAP[0]) and _inside(
                self.region, x, y, footprint_radius(cat)
            ):
                rel = np.array([x - self.tx, y - self.ty])
                out = rel - (rel @ w) * w
                out /= np.linalg.norm(out)
                beta = float(rng.uniform(0.0, 0.5))  # the hand pushes outward and a little forward (-w)
                push = np.cos(beta) * out - np.sin(beta) * w
                return x, y, push / np.linalg.norm(push)
        return None


def _place_cascade_side(lay: _Layout, side: int, low: list[Category], high: list[Category]) -> dict[str, Any]:
    """A cheap ring object, an expensive one just behind it along the push; their names and gap."""
    for _ in range(40):
        ca, ch = lay.pick(low), lay.pick(high)
        spot = lay.ring_spot(side, ca)
        if spot is None:
            continue
        x, y, push = spot
        g = float(lay.rng.uniform(*CASCADE_GAP))
        hx, hy = np.array([x, y]) + (footprint_radius(ca) + footprint_radius(ch) + g) * push
        lay.placed.append((x, y, footprint_radius(ca)))
        ok = _free(lay.placed, hx, hy, footprint_radius(ch), 0.004) and _inside(
            lay.region, hx, hy, footprint_radius(ch)
        )
        lay.placed.pop()
        if ok:
            a_obj = lay.add(ca, x, y)
            h_obj = lay.add(ch, float(hx), float(hy))
            return {"cascade_front": a_obj.name, "cascade_behind": h_obj.name, "cascade_gap_m": round(g, 4)}
    return {}


def _place_free_side(lay: _Layout, side: int, mid: list[Category]) -> dict[str, Any]:
    """A medium ring object with nothing behind it (that space reserved); its name."""
    for _ in range(40):
        cm = lay.pick(mid)
        spot = lay.ring_spot(side, cm)
        if spot is None:
            continue
        x, y, push = spot
        rm = footprint_radius(cm)
        cx, cy = np.array([x, y]) + (rm + FREE_BEHIND / 2) * push
        if not _free(lay.placed, float(cx), float(cy), FREE_BEHIND / 2, 0.0):
            continue
        m_obj = lay.add(cm, x, y)
        lay.reserved.append((float(cx), float(cy), FREE_BEHIND / 2))
        return {"free_front": m_obj.name}
    return {}


def _place_corridor(lay: _Layout, calm: list[Category], n: int) -> None:
    """One or two calm objects between the ring and the robot, along the approach direction (at most n in all)."""
    rng, w = lay.rng, lay.w
    n_corr = min(n - len(lay.objects), int(rng.integers(1, 3)))
    goal_n = len(lay.objects) + n_corr
    for _ in range(300):
        if len(lay.objects) >= goal_n:
            break
        cat = lay.pick(calm)
        r = footprint_radius(cat)
        s_, t_ = rng.uniform(0.13, 0.24), rng.uniform(-0.08, 0.08)
        x, y = lay.tx + s_ * w[0] - t_ * w[1], lay.ty + s_ * w[1] + t_ * w[0]
        if (
            _free(lay.placed, x, y, r, float(rng.uniform(*GAP)))
            and _free(lay.reserved, x, y, r, 0.0)
            and _inside(lay.region, x, y, r)
        ):
            lay.add(cat, x, y)


def _place_fill(lay: _Layout, cats: tuple[Category, ...], n: int, max_height: float) -> None:
    """Fill objects of any category that fits under ``max_height``, anywhere free, up to n objects in all."""
    rng, region = lay.rng, lay.region
    for _ in range(3000):
        if len(lay.objects) >= n:
            break
        cat = cats[int(rng.integers(len(cats)))]
        if 2 * _half_height(cat) > max_height:
            continue
        r = footprint_radius(cat)
        x, y = rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])
        if (
            _inside(region, x, y, r)
            and _free(lay.placed, x, y, r, float(rng.uniform(*GAP)))
            and _free(lay.reserved, x, y, r, 0.0)
        ):
            lay.add(cat, x, y)


def _cascade_layout(
    rng: np.random.Generator,
    target: Category,
    tx: float,
    ty: float,
    n: int,
    cats: tuple[Category, ...],
    support_z: float,
    region: Region,
    max_height: float,
) -> tuple[list[MovableObject], dict[str, Any]]:
    """Target, both ring sides, corridor and fill (see the comment above): (objects, target first; structure)."""
    lay = _Layout(rng, target, tx, ty, support_z, region)
    reach = _half_height(target) + 0.01
    fits = [c for c in cats if 2 * _half_height(c) <= max_height and footprint_radius(c) <= 0.07]
    ring = [c for c in fits if 2 * _half_height(c) >= reach]
    low, mid = [c for c in ring if c.risk_level <= 1], [c for c in ring if 1 <= c.risk_level <= 2]
    high = [c for c in fits if c.risk_level >= 3]
    cascade_side = 1 if rng.uniform() < 0.5 else -1
    structure: dict[str, Any] = {"cascade_side": "left" if cascade_side > 0 else "right"}
    structure |= _place_cascade_side(lay, cascade_side, low, high)
    structure |= _place_free_side(lay, -cascade_side, mid)
    _place_corridor(lay, [c for c in fits if c.risk_level <= 2], n)
    _place_fill(lay, cats, n, max_height)
    return lay.objects, structure


def _refuse_short_layout(family: str, seed: int, asked: int | None, placed: int) -> None:
    """ConfigError when a layout asked for ``asked`` objects holds fewer: a scene of 38 objects must not
    be reported as one of 60."""
    if asked is not None and placed < asked:
        from casco_robot.errors import ConfigError

        raise ConfigError(
            f"{family} layout seed {seed}: only {placed} of the {asked} objects asked for fit around the target "
            f"(the layout keeps its gaps and free corridor); ask for at most {placed} objects"
        )


def tabletop_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Tabletop family: 7-11 objects around a target mid-table, with a cascade side and a free side.

    The goal is a pre-grasp pose at the target (approach from the robot's side, 2 cm standoff);
    ``scene.metadata["structure"]`` names the cascade side's pair and the free side's object.
    """
    rng = np.random.default_rng(10_000 + seed)
    n = int(rng.integers(7, 12)) if n_objects is None else int(n_objects)
    if n < 1:
        raise ValueError(f"n_objects must be >= 1, got {n_objects}")
    tcat = category(TARGET_LABELS[int(rng.integers(len(TARGET_LABELS)))])
    tx, ty = rng.uniform(0.60, 0.66), rng.uniform(-0.08, 0.08)
    objects, structure = _cascade_layout(rng, tcat, tx, ty, n, CATEGORIES, TABLE_TOP_Z, (0.30, 0.92, -0.45, 0.45), 1.0)
    _refuse_short_layout("tabletop", seed, n_objects, len(objects))
    return Scene(
        name=f"tabletop-{seed}",
        statics=table_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "tabletop", "seed": seed, "structure": structure},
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
SHELF_CATEGORIES = tuple(
    c for c in CATEGORIES if 2 * _half_height(c) < BOARD_TOPS[2] - BOARD_THICKNESS - BOARD_TOPS[1] - 0.03
)


def shelf_statics() -> list[StaticObstacle]:
    """Boards, two side walls and a back wall as static boxes of one obstacle."""
    cx = SHELF_FRONT_X + SHELF_DEPTH / 2
    half = (SHELF_DEPTH / 2, SHELF_HALF_WIDTH, BOARD_THICKNESS / 2)
    shapes = [Shape.box(half, Pose.of((0.0, 0.0, top - BOARD_THICKNESS / 2))) for top in BOARD_TOPS]
    z0, z1 = BOARD_TOPS[0] - BOARD_THICKNESS, BOARD_TOPS[-1]
    zc, hz = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    for side in (-1.0, 1.0):
        shapes.append(
            Shape.box(
                (SHELF_DEPTH / 2, WALL_THICKNESS / 2, hz),
                Pose.of((0.0, side * (SHELF_HALF_WIDTH + WALL_THICKNESS / 2), zc)),
            )
        )
    shapes.append(
        Shape.box(
            (WALL_THICKNESS / 2, SHELF_HALF_WIDTH + WALL_THICKNESS, hz),
            Pose.of((SHELF_DEPTH / 2 + WALL_THICKNESS / 2, 0.0, zc)),
        )
    )
    return [StaticObstacle("shelf", shapes, Pose.of((cx, 0.0, 0.0)), friction=0.7, rgba=(0.6, 0.45, 0.3, 1))]


def shelf_instance(seed: int, n_objects: int | None = None) -> Scene:
    """Shelf family: a shelf with static boards, 6-8 objects on one board, the target near the back.

    Same structure as the tabletop family (cascade side, free side, corridor towards the open
    front, fill); ``scene.metadata["structure"]`` names it.
    """
    rng = np.random.default_rng(20_000 + seed)
    n = int(rng.integers(6, 9)) if n_objects is None else int(n_objects)
    if n < 1:
        raise ValueError(f"n_objects must be >= 1, got {n_objects}")
    tcat = category(("soda can", "plastic bottle", "mug")[int(rng.integers(3))])
    tx, ty = SHELF_BACK_X - footprint_radius(tcat) - 0.03, float(rng.uniform(-0.08, 0.08))
    region = (SHELF_FRONT_X + 0.01, SHELF_BACK_X - 0.005, -SHELF_HALF_WIDTH + 0.01, SHELF_HALF_WIDTH - 0.01)
    height = BOARD_TOPS[2] - BOARD_THICKNESS - BOARD_TOPS[1] - 0.03
    objects, structure = _cascade_layout(rng, tcat, tx, ty, n, SHELF_CATEGORIES, SHELF_BOARD_Z, region, height)
    _refuse_short_layout("shelf", seed, n_objects, len(objects))
    return Scene(
        name=f"shelf-{seed}",
        statics=shelf_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[0].name, standoff=0.02),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "shelf", "seed": seed, "structure": structure},
    )


FAMILIES = {"tabletop": tabletop_instance, "shelf": shelf_instance}
