"""One planning episode end to end: goal -> roadmap -> transition model -> CaSCo search.

``Planner(scene, risks, options)`` resolves the goal by IK, loads or builds the roadmap (cached),
builds the MuJoCo transition model of the episode (X0 = the scene's arrangement) and answers
``plan()`` for the start and ``replan(vertex, observed, paid)`` for discrepancy-triggered
replanning. The roadmap, transition model and its cache of edge data are shared between the
first plan and every replan of the episode.

Search defaults (``planner_search_options``): the planner's problem, i.e. risk-optimal over *simple*
start-goal paths (no roadmap vertex revisited: the augmented space is then finite, so the
search always terminates), risk-only stopping (length orders the search and breaks ties
among the routes it finds, but equal-risk alternatives are not explored to prove
shortness), a 300 s budget as in the paper, and the project's fastest optimal variant
``FAST_HEURISTIC`` (see docs/measurements.md#the-planners-default-heuristic), prepared up front only
on graphs of at most ``CERTAIN_EDGE_LIMIT`` edges (larger ones start at once with the per-edge lazy
certain bound). ``graph="roadmap"`` first solves the routes union and searches the whole roadmap from
its route as the incumbent (``seed_from_routes``; docs/roadmap-search.md).

Roadmap defaults (``RoadmapParams``): K = 30 routes diversified by edge and workspace-
corridor penalties, side-entry samples for reaching through clutter, and a goal region of up to six
pre-grasp yaws, each entered along its approach axis through a chain of approach vertices
(docs/routes.md has the measurements).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.robot import robot_for
from casco_robot.scene import Arrangement, Scene
from planning.graph import RoadmapGraph
from planning.hypotheses import EnsembleModel, HypothesisOptions, hypothesis_model
from planning.roadmap import Roadmap, RoadmapParams, load_or_build
from planning.rollout import MujocoTransitionModel, RolloutOptions
from planning.search import SearchOptions, SearchResult, casco_search
from planning.transition import Edge, Transition, TransitionModel

GRAPH_MODES = ("routes", "roadmap")

# The planner's default optimal variant, by paired timings of the default search: lazy Dijkstra ("zero") runs
# a few more rollouts than the certain bound but skips its up-front labels and starts speculating at once
# (see docs/measurements.md#the-planners-default-heuristic).
FAST_HEURISTIC = "zero"
# The certain bound labels every goal-reachable edge before the first rollout: above this many edges the search
# starts at once with the per-edge lazy certain bound instead
# (see docs/measurements.md#when-the-certain-bound-is-prepared).
CERTAIN_EDGE_LIMIT = 400


def planner_search_options(**overrides: Any) -> SearchOptions:
    """The planner's default search: simple paths, risk-only stopping, 300 s budget, FAST_HEURISTIC
    (prepared up front only on graphs of at most CERTAIN_EDGE_LIMIT edges)."""
    base: dict[str, Any] = dict(
        heuristic=FAST_HEURISTIC,
        simple_paths=True,
        length_optimal=False,
        time_budget_s=300.0,
        certain_edge_limit=CERTAIN_EDGE_LIMIT,
    )
    return SearchOptions(**(base | overrides))


@dataclass
class PlannerOptions:
    """Options of a planning episode.

    Fields:
        graph: "routes" searches the union of the K diversified routes (the paper's setting),
            "roadmap" the whole roadmap.
        seed_from_routes: with graph "roadmap", first solve the routes union (the same search
            options, sharing the time budget) and start the whole-roadmap search from its route as
            the incumbent: the result is then never worse than the routes optimum, is available
            after seconds, and "optimal" still means optimal on the whole roadmap.
        roadmap: PRM parameters (node count, k, routes, seed, ...).
        rollout: transition model settings (tolerances, settling, shortcut, workers).
        search: search settings (default ``planner_search_options()``: simple paths, risk-only
            stopping, 300 s budget, the fastest optimal heuristic).
        hypotheses: physics hypotheses the plan must hold in (``members`` > 1: risk-bounded CaSCo over an
            ensemble, planning/hypotheses.py; 1, the default: the nominal scene only).
        cache_dir: where roadmaps are cached (None: never cached).
    """

    graph: str = "routes"
    seed_from_routes: bool = True
    roadmap: RoadmapParams = field(default_factory=RoadmapParams)
    rollout: RolloutOptions = field(default_factory=RolloutOptions)
    search: SearchOptions = field(default_factory=planner_search_options)
    hypotheses: HypothesisOptions = field(default_factory=HypothesisOptions)
    cache_dir: str | None = ".casco-cache"
    progress: bool = False


@dataclass
class PlanResult:
    """A plan: the search result plus what produced it."""

    search: SearchResult
    roadmap: Roadmap
    graph: RoadmapGraph
    setup_time_s: float  # goal + roadmap + transition model
    seed: SearchResult | None = None  # graph "roadmap": the routes-union search that gave the incumbent

    @property
    def found(self) -> bool:
        """True if the search found a route."""
        return self.search.found

    @property
    def path(self) -> list[int]:
        """The roadmap vertex path of the plan."""
        return self.search.path


class BlockedEdges:
    """``model`` with the directed ``edges`` failing ("blocked") from ``arrangement``: what the real arm
    met there overrides the believed scene's rollout. Every other transition is the model's own."""

    def __init__(self, model: TransitionModel, arrangement: Arrangement, edges: Sequence[tuple[int, int]]) -> None:
        self._model = model
        self._at = arrangement
        self._edges = {(int(u), int(v)) for u, v in edges}

    def _blocked(self, arrangement: Arrangement, edge: Edge) -> Transition | None:
        if (int(edge[0]), int(edge[1])) in self._edges and arrangement == self._at:
            return Transition(None, failure="blocked", detail=f"edge {edge[0]}->{edge[1]} stopped the real arm")
        return None

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        return self._blocked(arrangement, edge) or self._model.simulate(arrangement, edge)

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        out = [self._blocked(x, e) for x, e in queries]
        rest = [q for q, tr in zip(queries, out) if tr is None]
        done = iter(self._model.simulate_batch(rest) if rest else [])
        return [tr if tr is not None else next(done) for tr in out]

    def shortcut_answer(self, arrangement: Arrangement, edge: Edge) -> Transition | None:
        answer = getattr(self._model, "shortcut_answer", None)
        return self._blocked(arrangement, edge) or (answer(arrangement, edge) if answer is not None else None)

    def __getattr__(self, name: str) -> Any:  # num_objects, certain_direct, stats, ...: the model's
        return getattr(self._model, name)


class PlanningError(CascoError):
    """The planner could not be set up (bad options, unreachable goal)."""


class Planner:
    """The planning episode of one scene. Call ``close()`` (or use ``with``) to stop the rollout threads."""

    def __init__(
        self, scene: Scene, risks: np.ndarray, options: PlannerOptions | None = None, roadmap: Roadmap | None = None
    ) -> None:
        self.options = options or PlannerOptions()
        if self.options.graph not in GRAPH_MODES:
            raise PlanningError(f"PlannerOptions.graph {self.options.graph!r} is not one of {GRAPH_MODES}")
        self.scene = scene
        self.risks = np.asarray(risks, dtype=float)
        if self.risks.shape != (len(scene.objects),):
            raise PlanningError(f"risks has shape {self.risks.shape}, the scene has {len(scene.objects)} objects")
        t0 = time.perf_counter()
        if roadmap is None:
            robot = robot_for(self.options.rollout.robot.arm)  # the robot section's joint ranges
            if self.options.cache_dir is None:
                from planning.roadmap import build_roadmap

                roadmap = build_roadmap(scene, self.options.roadmap, progress=self.options.progress, robot=robot)
            else:
                roadmap = load_or_build(
                    scene, self.options.roadmap, self.options.cache_dir, progress=self.options.progress, robot=robot
                )
        self.roadmap = roadmap
        self.graph = self._graph(self.options.graph)
        self.routes_graph = (
            self._graph("routes")
            if self.options.graph == "roadmap" and self.options.seed_from_routes and roadmap.routes
            else None
        )
        self.model = self._new_model()
        self.setup_time_s = time.perf_counter() - t0

    def _graph(self, mode: str) -> RoadmapGraph:
        """Search graph in the roadmap's own vertex numbering (so edges index ``roadmap.configs``)."""
        rm = self.roadmap
        if mode == "roadmap":
            neighbors = [tuple(int(w) for w in ws) for ws in rm.neighbors]
        else:
            if not rm.routes:
                raise PlanningError("the roadmap has no start-goal route: the goal is not connected to the start")
            adj: list[set[int]] = [set() for _ in range(rm.num_vertices)]
            for r in rm.routes:
                for a, b in zip(r[:-1], r[1:]):
                    adj[a].add(int(b))
                    adj[b].add(int(a))
            neighbors = [tuple(sorted(a)) for a in adj]
        return RoadmapGraph.of(neighbors, edge_length=rm.edge_length)

    def close(self) -> None:
        """Stop the transition model's rollout threads."""
        self.model.close()

    def fresh_model(self) -> MujocoTransitionModel | EnsembleModel:
        """Replace the transition model by a new one (empty edge cache, labels and stats), so the next
        search pays its own edge preparation: what comparisons of planning time between methods need."""
        self.model.close()
        self.model = self._new_model()
        return self.model

    def _new_model(self) -> MujocoTransitionModel | EnsembleModel:
        """The episode's transition model: X0 = the scene's arrangement, on the roadmap's vertices; with
        ``options.hypotheses.members`` > 1 the ensemble of the scene's physics hypotheses."""
        hyp = self.options.hypotheses
        if hyp.enabled:
            return hypothesis_model(
                self.scene, self.roadmap.configs, self.options.rollout, hyp, start_arrangement=self.scene.arrangement()
            )
        return MujocoTransitionModel(
            self.scene, self.roadmap.configs, self.options.rollout, start_arrangement=self.scene.arrangement()
        )

    def __enter__(self) -> Planner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def plan(self, search: SearchOptions | None = None) -> PlanResult:
        """Plan from the roadmap's start vertex and the scene's arrangement."""
        return self.replan(self.roadmap.start, self.scene.arrangement(), 0, search)

    def replan(
        self,
        vertex: int,
        arrangement: Arrangement,
        paid: int,
        search: SearchOptions | None = None,
        blocked: Sequence[tuple[int, int]] = (),
    ) -> PlanResult:
        """Plan from ``vertex`` with the objects at ``arrangement`` and ``paid`` already displaced.

        With simple paths the new route is simple from ``vertex`` on (vertices the robot passed
        before the replan may be used again: the scene has changed since). With graph "roadmap" the
        routes-union optimum from ``vertex`` (if the routes pass through it) seeds the search.
        ``blocked``: directed edges the real arm was stopped on from ``arrangement`` (a reflex the
        believed scene does not predict); from that arrangement they are failed transitions."""
        options = search or self.options.search
        goals = [int(g) for g in self.roadmap.goals]
        model: TransitionModel = BlockedEdges(self.model, arrangement, blocked) if blocked else self.model

        def search_on(graph: RoadmapGraph, options: SearchOptions, incumbent: list[int] | None = None) -> SearchResult:
            return casco_search(
                graph,
                model,
                self.risks,
                int(vertex),
                goals,
                arrangement,
                paid=int(paid),
                options=options,
                incumbent=incumbent,
            )

        seed, incumbent = None, None
        t0 = options.clock()
        if self.routes_graph is not None and self.routes_graph.neighbors[int(vertex)]:
            seed = search_on(self.routes_graph, options)
            incumbent = seed.path if seed.found else None
            if options.time_budget_s is not None:
                # the two searches share the budget (a spent budget still evaluates the incumbent)
                rest = max(options.time_budget_s - (options.clock() - t0), 1e-6)
                options = replace(options, time_budget_s=rest)
        res = search_on(self.graph, options, incumbent)
        return PlanResult(res, self.roadmap, self.graph, self.setup_time_s, seed)
