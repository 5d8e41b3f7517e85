"""Seeded shelf-reaching scenes: a shelf of static boards in front of the Panda, clutter on the middle board.

The shelf stands with its open front facing the robot (base at the origin, x forward): side
walls, a back wall and horizontal boards; ``n_objects`` objects stand on the middle board
and the goal is a pre-grasp at one of them, so the arm must reach into the compartment.
"""

from __future__ import annotations

import numpy as np

from casco_robot.robot import Q_HOME
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace
from experiments.scenarios import CATEGORIES, footprint_radius, make_object

SHELF_FRONT_X = 0.45  # m, front edge of the boards
SHELF_DEPTH = 0.32
SHELF_HALF_WIDTH = 0.40
BOARD_THICKNESS = 0.02
BOARD_TOPS = (0.05, 0.40, 0.75, 1.10)  # m, z of each board's top face; objects stand on the second
WALL_THICKNESS = 0.02


def shelf_statics() -> list[StaticObstacle]:
    """Boards, two side walls and a back wall as static boxes."""
    cx = SHELF_FRONT_X + SHELF_DEPTH / 2
    half = (SHELF_DEPTH / 2, SHELF_HALF_WIDTH, BOARD_THICKNESS / 2)
    shapes = [Shape.box(half, Pose.of((0.0, 0.0, top - BOARD_THICKNESS / 2))) for top in BOARD_TOPS]
    z0, z1 = BOARD_TOPS[0] - BOARD_THICKNESS, BOARD_TOPS[-1]
    zc, hz = 0.5 * (z0 + z1), 0.5 * (z1 - z0)
    for side in (-1.0, 1.0):
        shapes.append(Shape.box((SHELF_DEPTH / 2, WALL_THICKNESS / 2, hz), Pose.of((0.0, side * (SHELF_HALF_WIDTH + WALL_THICKNESS / 2), zc))))
    shapes.append(Shape.box((WALL_THICKNESS / 2, SHELF_HALF_WIDTH + WALL_THICKNESS, hz), Pose.of((SHELF_DEPTH / 2 + WALL_THICKNESS / 2, 0.0, zc))))
    return [StaticObstacle("shelf", shapes, Pose.of((cx, 0.0, 0.0)), friction=0.7, rgba=(0.6, 0.45, 0.3, 1))]


def shelf(seed: int = 0, n_objects: int = 8, gap: float = 0.01) -> Scene:
    """A shelf with ``n_objects`` objects on its middle board; goal: pre-grasp at the object deepest inside."""
    rng = np.random.default_rng(seed)
    support = BOARD_TOPS[1]
    height = BOARD_TOPS[2] - BOARD_THICKNESS - support
    cats = [c for c in CATEGORIES if 2 * (c.size[2] if c.kind == "box" else c.size[1]) < height - 0.03]
    objects: list[MovableObject] = []
    placed: list[tuple[float, float, float]] = []
    attempts = 0
    while len(objects) < n_objects:
        attempts += 1
        if attempts > 20000:
            raise RuntimeError(f"could not place {n_objects} objects on the shelf (seed {seed}); lower n_objects or gap")
        cat = cats[int(rng.integers(len(cats)))]
        r = footprint_radius(cat)
        x = rng.uniform(SHELF_FRONT_X + r + 0.01, SHELF_FRONT_X + SHELF_DEPTH - r - 0.01)
        y = rng.uniform(-SHELF_HALF_WIDTH + r + 0.02, SHELF_HALF_WIDTH - r - 0.02)
        if any(np.hypot(x - px, y - py) < r + pr + gap for px, py, pr in placed):
            continue
        placed.append((x, y, r))
        objects.append(make_object(f"{cat.label.replace(' ', '_')}_{len(objects)}", cat, x, y, float(rng.uniform(-np.pi, np.pi)), support_z=support))
    deepest = max(range(len(objects)), key=lambda i: objects[i].pose.position[0] - 0.3 * abs(objects[i].pose.position[1]))
    return Scene(
        name=f"shelf-{seed}",
        statics=shelf_statics(),
        objects=objects,
        q_start=tuple(Q_HOME.tolist()),
        goal=Goal.at_object(objects[deepest].name),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
        metadata={"family": "shelf", "seed": seed},
    )
