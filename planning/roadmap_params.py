"""Parameters of the roadmap (planning/roadmap.py, ``build_roadmap``) and its construction error.

``RoadmapParams`` holds every parameter of the PRM, its routes and goal region; all of them but
the worker count enter the roadmap's cache key. Both names are importable from
:mod:`planning.roadmap` too.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from casco_robot.errors import CascoError
from planning.collision import CollisionOptions
from planning.goals import GoalOptions


class RoadmapError(CascoError):
    """The roadmap cannot be built as asked (start in collision, start and goal not connected, bad parameters)."""


@dataclass
class RoadmapParams:
    """Roadmap construction parameters (all of them enter the cache key).

    n_nodes: sampled nodes (start and goal configurations come on top). Paper: 1200.
    k_neighbors: nearest neighbours each node is connected to (before collision checks).
    k_terminal: nearest neighbours the start and each goal are connected to.
    n_routes: diversified start-goal routes K: 30 by default; the paper used 15 (why 30:
        docs/measurements.md#routes-k--30).
    seed: random seed of the node sampling.
    focus_fraction: share of nodes whose TCP lies in the clutter region.
    goal_fraction: share of nodes sampled around the goal configurations.
    goal_sigma: standard deviation (rad) of those samples.
    focus_margin: horizontal growth (m) of the objects' bounding box for the clutter region.
    focus_height: height (m) of the clutter region above the highest object top.
    focus_up_max: largest upward component of the TCP approach axis accepted in the clutter region.
    side_fraction: share of nodes sampled in task space for reaching *through* the clutter from
        the side: the TCP between the support and the clutter tops, the approach axis near
        horizontal (pointing away from the robot base, yaw spread ``side_yaw_spread``) and the
        fingers closing horizontally, turned into configurations by IK seeded from the goal
        configurations. k-NN edges between them then move the hand sideways through the gaps
        instead of coming down onto the objects.
    side_yaw_spread: half-width (rad) of the side samples' approach yaw around the radial direction.
    side_tilt: largest downward tilt (rad) of the side samples' approach axis.
    joint_weights: per-joint weights of the joint-space metric (None = unweighted).
    route_penalty: weight multiplier on the edges of found routes (> 1).
    corridor_penalty: weight multiplier on every edge touching a vertex whose TCP lies within
        ``corridor_radius`` of a found route's TCP path (the route's own vertices included), so
        the next route takes another vertex and another workspace corridor, not only another
        edge (1 = edge penalties only).
    corridor_radius: radius (m) of a route's workspace corridor.
    approach_distance: for pose and object goals, > 0 adds per goal configuration an approach
        vertex with the TCP this far back along its approach axis (IK seeded by the goal), and
        the goal is reached only through the straight approach edge from it (0 = goals join the
        k-NN graph like any vertex).
    approach_steps: approach vertices per goal, evenly spaced back to ``approach_distance``; only
        the outermost joins the k-NN graph, so every route ends with a straight insertion along
        the approach axis (a chain of short edges: the TCP stays close to the line).
    max_route_attempts: Dijkstra runs allowed to find the K distinct routes.
    workers: processes for edge checking (1 = in-process; forked workers share the checker; the
        result does not depend on it, so it is not part of the cache key).
    collision: collision checker options.
    goals: goal resolution options.
    """

    n_nodes: int = 1200
    k_neighbors: int = 15
    k_terminal: int = 30
    n_routes: int = 30
    seed: int = 0
    focus_fraction: float = 0.2
    goal_fraction: float = 0.05
    goal_sigma: float = 0.35
    focus_margin: float = 0.15
    focus_height: float = 0.30
    focus_up_max: float = 0.3
    joint_weights: tuple[float, ...] | None = None
    side_fraction: float = 0.3
    side_yaw_spread: float = 0.8
    side_tilt: float = 0.35
    route_penalty: float = 2.0
    corridor_penalty: float = 1.5
    corridor_radius: float = 0.04
    approach_distance: float = 0.24
    approach_steps: int = 3
    max_route_attempts: int = 200
    workers: int = 2
    collision: CollisionOptions = field(default_factory=CollisionOptions)
    goals: GoalOptions = field(default_factory=GoalOptions)

    def validate(self) -> None:
        """Raise RoadmapError naming the first parameter outside its range."""
        if self.n_nodes < 2:
            raise RoadmapError(f"n_nodes must be >= 2, got {self.n_nodes}")
        if not 1 <= self.k_neighbors < self.n_nodes:
            raise RoadmapError(f"k_neighbors must be in [1, n_nodes), got {self.k_neighbors}")
        if self.n_routes < 1:
            raise RoadmapError(f"n_routes must be >= 1, got {self.n_routes}")
        if not (
            0 <= self.focus_fraction
            and 0 <= self.goal_fraction
            and 0 <= self.side_fraction
            and self.focus_fraction + self.goal_fraction + self.side_fraction <= 1
        ):
            raise RoadmapError(
                f"focus_fraction + goal_fraction + side_fraction must be within [0, 1], got {self.focus_fraction} + {self.goal_fraction} + {self.side_fraction}"
            )
        if self.route_penalty <= 1.0:
            raise RoadmapError(f"route_penalty must be > 1, got {self.route_penalty}")
        if self.approach_steps < 1:
            raise RoadmapError(f"approach_steps must be >= 1, got {self.approach_steps}")
        if self.corridor_penalty < 1.0:
            raise RoadmapError(f"corridor_penalty must be >= 1, got {self.corridor_penalty}")
        if self.corridor_radius < 0.0:
            raise RoadmapError(f"corridor_radius must be >= 0, got {self.corridor_radius}")
        if self.joint_weights is not None and (len(self.joint_weights) != 7 or min(self.joint_weights) <= 0):
            raise RoadmapError(f"joint_weights must be 7 positive numbers, got {self.joint_weights}")

    def to_json(self) -> dict:
        """The parameters as a JSON-ready dict (nested options included)."""
        return dataclasses.asdict(self)

    @staticmethod
    def from_json(d: dict) -> RoadmapParams:
        """Parameters from :meth:`to_json`'s dict (tuples and nested options restored)."""
        d = dict(d)
        d["collision"] = CollisionOptions(**d["collision"])
        g = dict(d["goals"])
        for k in ("yaw_offsets", "height_offsets", "finger_axes"):
            g[k] = tuple(g[k])
        d["goals"] = GoalOptions(**g)
        if d.get("joint_weights") is not None:
            d["joint_weights"] = tuple(d["joint_weights"])
        return RoadmapParams(**d)
