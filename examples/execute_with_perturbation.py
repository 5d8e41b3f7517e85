"""Execute a plan on the simulated robot in a world that differs from the planner's belief, and replan.

    python examples/execute_with_perturbation.py [--smoke]

The planner believes the scene as given; the simulated backend runs a *true* world in which
every object stands a little off its believed place (2 cm standard deviation, as a perception
error would leave it). After each edge the executor compares
the observed arrangement with the plan's prediction; when an object is more than 2 cm (or
15 deg) off, it replans from the current vertex with the observed arrangement, the objects
already displaced counted as paid. If the true world stops the arm (its tracking-error limit, as
the Franka's reflexes would), the executor recovers, backs off to the edge's start vertex and
replans with that edge blocked. ``--smoke`` (or CASCO_EXAMPLES_SMOKE=1): small roadmap.
"""

import argparse
import os

from casco_robot import benchmark_instance
from execution import Executor, ExecutorOptions, Perturbation, PlannerReplanner, SimulatedBackend, execution_plan
from planning import Planner, PlannerOptions, RoadmapParams, planner_search_options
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

# Reality: each object shifted on the table by a seeded planar offset (std 2 cm). Perturbation can
# also scale masses and frictions per object or at random (mass_scale, random_friction_scale, ...).
reality = Perturbation(position_noise=0.02, seed=1)

with Planner(scene, risks, options) as planner:
    plan = planner.plan()
    print(f"plan: {plan.search.status}, {len(plan.path) - 1} edges, planned risk {plan.search.cost:.1f}")

    # the executor's replan callable: Planner.replan with blocked edges, vanished objects left out
    replan = PlannerReplanner(planner, on_replan=lambda vertex: print(f"  replanning from vertex {vertex}"))
    backend = SimulatedBackend(scene, perturbation=reality)  # realtime=False by default: faster than real time
    executor = Executor(backend, risks, scene.object_names, ExecutorOptions(robot=options.rollout.robot))
    # Displacement is measured from the arrangement observed before the first motion (the true one).
    with replan:
        report = executor.run(execution_plan(plan), replan)

for e in report.edges:
    print(
        f"edge {e.index} {e.edge}: {e.duration:.2f} s, worst object {scene.object_names[e.worst_object] if e.worst_object >= 0 else '-'} "
        f"{e.position_error * 100:.1f} cm off the prediction"
    )
for r in report.replans:
    paid = [scene.object_names[i] for i in range(len(risks)) if r.paid >> i & 1]
    print(f"replan after edge {r.after_edge}: {r.reason}; paid {paid}; new plan with {r.new_plan_edges} edges")
for c in report.recoveries:
    print(f"recovered a fault on edge {c.edge}: backed off {c.back_off:.3f} rad; the edge was blocked in the replan")
print(
    f"execution: {report.status}, {len(report.replans)} replans, displaced {report.displaced_names}, realized risk {report.realized_risk:.1f}"
)
