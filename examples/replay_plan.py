"""Plan, then replay the plan from the initial scene in a fresh simulation, beside a baseline's path.

    python examples/replay_plan.py [--smoke]

The replay is how the evaluation judges every method: the returned vertex path is rolled out
edge by edge in a new MuJoCo transition model (every edge simulated, no shortcut), each edge
starting where the previous one really left the objects. CaSCo's own prediction uses the same
physics, so its replay realizes the planned sets; Shortest Soft ignores the objects when it
plans and meets them only here. ``--smoke`` (or CASCO_EXAMPLES_SMOKE=1): small roadmap.
"""

import argparse
import os

from casco_robot import benchmark_instance
from experiments import replay_path
from planning import Planner, PlannerOptions, RoadmapParams, bits, planner_search_options, run_method
from risk import risks_vector

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--smoke", action="store_true", default=os.environ.get("CASCO_EXAMPLES_SMOKE") == "1")
args = parser.parse_args()

scene = benchmark_instance("shelf", 1)  # a benchmark instance; levels come with its objects
risks = risks_vector(scene)
roadmap = RoadmapParams(n_nodes=200, n_routes=4) if args.smoke else RoadmapParams()
options = PlannerOptions(
    roadmap=roadmap,
    search=planner_search_options(time_budget_s=20.0 if args.smoke else 300.0),
    cache_dir=".casco-cache",
)
names = scene.object_names

with Planner(scene, risks, options) as planner:
    for method in ("casco_certain", "shortest_soft"):
        plan = run_method(planner, method)  # same roadmap, start arrangement and risks for every method
        replay = replay_path(scene, planner.roadmap.configs, plan.path, risks, goals=list(planner.roadmap.goals))
        print(
            f"{method}: {plan.status}, {len(plan.path) - 1} edges, planned cost {plan.planned_cost:.1f}, {plan.rollouts} rollouts"
        )
        print(
            f"  replay: success {replay.success} ({replay.failure or 'no failure'}), realized risk {replay.realized_risk:.1f}, "
            f"objects moved {replay.displacement_m:.3f} m in total"
        )
        print(
            f"  direct {[names[i] for i in bits(replay.direct)]}, cascade only {[names[i] for i in bits(replay.cascade)]}"
        )
        if plan.search is not None:
            predicted = 0
            for a, b in zip(plan.search.direct, plan.search.cascade):
                predicted |= a | b
            print(f"  the replay realizes the predicted displaced set: {predicted == replay.displaced}")
