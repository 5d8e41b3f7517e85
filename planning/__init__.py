"""Planning: roadmap, transition model (MuJoCo rollouts), CaSCo search, heuristics, baselines, goals.

The names a user needs, importable from here (``from planning import Planner, PlannerOptions``);
each lives in the module named in ``_EXPORTS`` and is imported on first use, so ``import
planning`` loads neither MuJoCo nor pinocchio.

Conventions: lengths in m, angles in rad, times in s. Joint configurations are (7,) arrays of
the Panda's arm joints (rad). Poses and arrangements are in the world frame (z up; the robot
base pose is ``Scene.robot_base``). Object sets are bitmasks over the scene's objects in scene
order (bit i = object i; ``bits`` / ``mask_of`` from :mod:`casco_robot.objectsets` convert). Risks are the r_i >= 0 of the objects,
in scene order (``risk.risks_vector``). See docs/design.md for the planning semantics.

- ``Planner(scene, risks, PlannerOptions())``: one planning episode (goal by IK, cached roadmap,
  transition model); ``plan()`` and ``replan(vertex, arrangement, paid)`` give a ``PlanResult``.
- ``SearchOptions`` / ``planner_search_options()``, ``casco_search``, ``SearchResult``,
  ``SearchStats``: the CaSCo search on any ``TransitionModel``.
- ``RoadmapParams``, ``Roadmap``, ``build_roadmap``, ``load_or_build``: the PRM.
- ``RolloutOptions``, ``MujocoTransitionModel``, ``Transition``, ``FAILURE_REASONS``: Simulate(X, e).
- ``METHODS``, ``run_method``, ``MethodResult``: the paper's baselines on the planner's roadmap.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "Planner": "planning.planner",
    "PlannerOptions": "planning.planner",
    "PlanResult": "planning.planner",
    "PlanningError": "planning.planner",
    "planner_search_options": "planning.planner",
    "FAST_HEURISTIC": "planning.planner",
    "GRAPH_MODES": "planning.planner",
    "SearchOptions": "planning.search_options",
    "SearchResult": "planning.search_options",
    "SearchStats": "planning.search_options",
    "casco_search": "planning.search",
    "HEURISTICS": "planning.heuristics",
    "RoadmapGraph": "planning.graph",
    "SearchInputError": "planning.graph",
    "RoadmapParams": "planning.roadmap_params",
    "Roadmap": "planning.roadmap",
    "RoadmapError": "planning.roadmap_params",
    "build_roadmap": "planning.roadmap",
    "load_or_build": "planning.roadmap",
    "RolloutOptions": "planning.rollout_options",
    "RolloutError": "planning.rollout_options",
    "RolloutStats": "planning.rollout_options",
    "MujocoTransitionModel": "planning.rollout",
    "Transition": "planning.transition",
    "TransitionModel": "planning.transition",
    "FAILURE_REASONS": "planning.transition",
    "bits": "casco_robot.objectsets",
    "mask_of": "casco_robot.objectsets",
    "GoalOptions": "planning.goals",
    "GoalError": "planning.goals",
    "resolve_goal": "planning.goals",
    "METHODS": "planning.baselines",
    "MethodResult": "planning.baselines",
    "run_method": "planning.baselines",
    "solve_mcr": "planning.static_mcr",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
