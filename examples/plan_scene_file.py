"""Plan on a scene file and print, for each edge of the plan, the objects it displaces.

    python examples/plan_scene_file.py [SCENE_DIR] [--smoke]

SCENE_DIR is a ``casco-scene`` directory (``Scene.save`` writes one; the format is documented in
``casco_robot/scene.py``). Without one, the example writes shelf benchmark instance 1 (8 objects
on a shelf board) to ``example_scene/`` and plans on that. ``--smoke`` (or
CASCO_EXAMPLES_SMOKE=1) plans on a small roadmap with a short budget, as the test suite does.
"""

import argparse
import os

from casco_robot import benchmark_instance, load_scene
from casco_robot.scene_file import save_scene
from planning import Planner, PlannerOptions, RoadmapParams, bits, planner_search_options
from risk import LabelTableEstimator, apply_report, format_risk_table, risks_vector

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("scene", nargs="?", help="scene directory (default: write shelf instance 1 to example_scene/)")
parser.add_argument("--smoke", action="store_true", default=os.environ.get("CASCO_EXAMPLES_SMOKE") == "1")
args = parser.parse_args()

if args.scene is None:
    args.scene = "example_scene"
    save_scene(benchmark_instance("shelf", 1), args.scene)
scene = load_scene(args.scene)  # validates every field; a bad one is named in the error

# Risk levels from the shipped label table, then r_i = w_level (default weights 0, 1, 3, 10, 30).
scene = apply_report(scene, LabelTableEstimator().assess(scene))
risks = risks_vector(scene)
print(format_risk_table(scene))

# The paper's setting is 1200 nodes and 15 routes; smoke size keeps the example under a few seconds.
roadmap = RoadmapParams(n_nodes=200, n_routes=4) if args.smoke else RoadmapParams()
options = PlannerOptions(
    roadmap=roadmap,
    search=planner_search_options(time_budget_s=20.0 if args.smoke else 300.0),
    cache_dir=".casco-cache",
)

with Planner(scene, risks, options) as planner:  # goal by IK, roadmap (cached), MuJoCo transition model
    result = planner.plan().search

names = scene.object_names
print(
    f"\nstatus {result.status}, planned risk {result.cost:.1f} (each displaced object paid once), {result.stats.rollouts} rollouts"
)
for k, (direct, cascade) in enumerate(zip(result.direct, result.cascade)):
    u, v = result.path[k], result.path[k + 1]
    print(
        f"edge {k}: {u:>4} -> {v:<4} direct {[names[i] for i in bits(direct)]}  cascade {[names[i] for i in bits(cascade)]}"
    )
