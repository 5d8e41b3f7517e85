"""Build a scene in code (table, objects, risk levels), plan on it and print what each edge displaces.

    python examples/build_scene.py [--smoke]

A mug stands behind a wine glass and a cardboard box; a sponge and a soda can sit further towards
the robot. Reaching the mug needs contact, and the plan should prefer pushing what is cheap to
disturb. ``--smoke`` (or CASCO_EXAMPLES_SMOKE=1): small roadmap, short budget.
"""

import argparse
import os

import numpy as np

from casco_robot import Q_HOME, Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace
from planning import Planner, PlannerOptions, RoadmapParams, bits, planner_search_options
from risk import RiskWeights, risks_vector

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--smoke", action="store_true", default=os.environ.get("CASCO_EXAMPLES_SMOKE") == "1")
args = parser.parse_args()


def upright(x, y, half_height, yaw=0.0):
    """Pose of an object standing on the table top (z = 0): its origin is its centre."""
    return Pose.of((x, y, half_height), (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)))


# World frame = robot base frame here: x forward, z up, metres; the table top is at z = 0.
table = StaticObstacle("table", [Shape.box((0.35, 0.5, 0.025))], Pose.of((0.6, 0.0, -0.025)))
target = (0.65, 0.0)
toward_robot = np.arctan2(-target[1], -target[0])


def beside_target(angle, gap):
    """A point `gap` m from the target along the direction `angle` off the target-to-robot line."""
    return target[0] + gap * np.cos(toward_robot + angle), target[1] + gap * np.sin(toward_robot + angle)


objects = [
    # name, label, shapes (in the object's frame), pose, mass (kg), friction, risk level 0..4
    MovableObject(
        "mug", "mug", [Shape.cylinder(0.04, 0.05)], upright(*target, 0.05), mass=0.3, friction=0.6, risk_level=2
    ),
    MovableObject(
        "wine_glass",
        "wine glass",
        [Shape.cylinder(0.035, 0.08)],
        upright(*beside_target(1.5, 0.1), 0.08),
        mass=0.15,
        friction=0.4,
        risk_level=3,
    ),
    MovableObject(
        "box",
        "cardboard box",
        [Shape.box((0.04, 0.035, 0.05))],
        upright(*beside_target(-0.9, 0.1), 0.05, 0.3),
        mass=0.15,
        friction=0.6,
        risk_level=0,
    ),
    MovableObject(
        "sponge",
        "sponge",
        [Shape.box((0.045, 0.03, 0.02))],
        upright(*beside_target(0.0, 0.16), 0.02),
        mass=0.02,
        friction=0.9,
        risk_level=0,
    ),
    MovableObject(
        "can",
        "soda can",
        [Shape.cylinder(0.033, 0.06)],
        upright(*beside_target(0.45, 0.19), 0.06),
        mass=0.35,
        friction=0.5,
        risk_level=2,
    ),
]
scene = Scene(
    name="built-in-code",
    statics=[table],
    objects=objects,
    q_start=tuple(Q_HOME),
    goal=Goal.at_object("mug", standoff=0.02),  # a pre-grasp pose 2 cm from the mug, resolved by IK
    workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),  # an object leaving it is a failure
)
risks = risks_vector(scene, RiskWeights(negligible=0.0, low=1.0, medium=3.0, high=10.0, critical=30.0))

roadmap = RoadmapParams(n_nodes=200, n_routes=4) if args.smoke else RoadmapParams()
options = PlannerOptions(
    roadmap=roadmap,
    search=planner_search_options(time_budget_s=20.0 if args.smoke else 300.0),
    cache_dir=".casco-cache",
)
with Planner(scene, risks, options) as planner:
    result = planner.plan().search

print(f"{scene.name}: {len(objects)} objects, risks {dict(zip(scene.object_names, risks.tolist()))}")
print(f"status {result.status}, planned risk {result.cost:.1f}, path {result.path}")
for k, (a, b) in enumerate(zip(result.direct, result.cascade)):
    print(
        f"  edge {k}: direct {[scene.object_names[i] for i in bits(a)]}, cascade {[scene.object_names[i] for i in bits(b)]}"
    )
