"""Motions the roadmap did not certify, and what the user sees before the arm first moves.

The roadmap's edges are certified free of the static obstacles when the roadmap is built; three
motions of a run are not roadmap edges: the move from wherever the arm stands to the plan's first
vertex, a re-sync segment (an edge started from the measured joints when a contact held the arm
off its vertex) and a recovery back-off (from where a fault stopped the arm to the edge's start
vertex). The executor checks each against the static obstacles (``SegmentChecker``: the
planner's ``planning.collision.StaticCollisionChecker``) before it is sent, and refuses one that
collides. For the re-sync segments and back-offs the movable objects are not obstacles (the arm is
among the objects the plan pushes, on purpose). The move to the start is no part of any plan and
the planner predicted nothing of it, so it is also checked against the objects where the scene
has them (``objects_as_obstacles``: each object's parts, as boxes bounding them, at its pose): a
move that would sweep through one is refused before anything moves.

``plan_preview`` is the text shown before the first motion (and asked to be confirmed on a real
robot): the move to the start, every edge with its duration and predicted pushes, the total.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.objectsets import names_of
from casco_robot.robot_settings import PANDA, ArmLimits
from casco_robot.scene import Scene, StaticObstacle
from casco_robot.timing import EdgeTrajectory, time_edge


class SegmentChecker(Protocol):
    """Checks a straight joint segment against the static obstacles (``StaticCollisionChecker``)."""

    def segment_collision(self, q_from: np.ndarray, q_to: np.ndarray) -> str | None:
        """None when the segment is free; else where and what it hits, as one phrase."""
        ...


def objects_as_obstacles(scene: Scene) -> Scene:
    """``scene`` with every movable object also a static obstacle where it stands (named "NAME (a movable object)"),
    for checking a motion that must touch nothing: the move to the plan's start."""
    extra = [StaticObstacle(f"{o.name} (a movable object)", list(o.shapes), o.pose) for o in scene.objects]
    return replace(scene, statics=[*scene.statics, *extra])


@dataclass
class StartMove:
    """The move from the measured joints to the plan's first vertex (timed, checked, not yet sent)."""

    vertex: int
    q_from: np.ndarray
    q_to: np.ndarray
    trajectory: EdgeTrajectory
    speed_factor: float

    @property
    def distance(self) -> float:
        """Largest joint distance (rad)."""
        return float(np.abs(self.q_to - self.q_from).max())

    @property
    def joint(self) -> int:
        """The joint (1..7) that moves farthest."""
        return int(np.argmax(np.abs(self.q_to - self.q_from))) + 1


def plan_preview(
    vertices: Sequence[int],
    vertex_configs: np.ndarray,
    direct: Sequence[int],
    cascade: Sequence[int],
    names: Sequence[str],
    speed_factor: float,
    start: StartMove | None,
    arm: ArmLimits = PANDA,
) -> str:
    """What the arm is about to do, one line per motion: the move to the start (or that the arm is
    there), each edge's duration at ``speed_factor`` under ``arm``'s limits (the time law the executor
    uses) and the objects it is predicted to push."""
    lines = []
    if start is None:
        lines.append(f"  start: the arm stands at the plan's first vertex {vertices[0]}")
    else:
        lines.append(
            f"  start: move {start.distance:.3f} rad (joint {start.joint} the most) from the current joints to "
            f"vertex {start.vertex} in {start.trajectory.duration:.2f} s at speed factor {start.speed_factor:g}, "
            "checked against the static obstacles"
        )
    total = 0.0
    for k in range(len(vertices) - 1):
        u, v = vertices[k], vertices[k + 1]
        try:
            duration = time_edge(vertex_configs[u], vertex_configs[v], speed_factor, arm).duration
        except CascoError as e:  # the executor refuses it when it comes to it
            lines.append(f"  edge {k + 1} ({u}->{v}): cannot be timed: {e}")
            continue
        total += duration
        a, b = direct[k], cascade[k] & ~direct[k]
        what = "no contact predicted"
        if a or b:
            what = "pushes " + ", ".join(
                [f"{n} (direct)" for n in names_of(a, names)] + [f"{n} (cascade)" for n in names_of(b, names)]
            )
        lines.append(f"  edge {k + 1} ({u}->{v}): {duration:.2f} s, {what}")
    head = (
        f"motion plan: {len(vertices) - 1} edges, {total:.2f} s at speed factor {speed_factor:g}"
        + (f" after the {start.trajectory.duration:.2f} s move to the start" if start is not None else "")
        + "; replans and recoveries follow the observations"
    )
    return "\n".join([head, *lines])
