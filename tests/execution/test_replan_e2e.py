"""The real replan path end to end: the planner's plan, the executor on the simulated backend, a true
world that differs from the belief, ``Planner.replan`` through the pipeline's plan conversion.

The believed world is the executor tests' scene with the mug moved to 5 cm beyond where the pushed
block comes to rest, so the plan (the only route: descend, push the block along +y, lift) predicts
that the block alone is displaced. In the true world the block and the mug are slippery and the mug
is light: the block slides on into the mug and the mug is displaced, an object the plan did not
predict. The observation after the push is off the prediction, so the executor replans; the mug
must then be in the paid set (observed displaced, not predicted), the new plan must not charge it
again, and the realized risk must count every displaced object once.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from casco_app.pipeline import to_execution_plan
from casco_robot.objectsets import bits
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Pose
from execution.executor import Executor, ExecutorOptions
from execution.sim_backend import Perturbation, SimulatedBackend
from planning.planner import Planner, PlannerOptions, planner_search_options
from planning.rollout import RolloutOptions
from tests.execution.helpers import POS_TOL, RISKS, ROT_TOL, SPEED, make_scene, vertex_configs
from tests.planning.test_search_mujoco import hand_roadmap

BLOCK, MUG, CAN = 0, 1, 2
ROUTE = [0, 1, 2, 3]
# Block at rest after the believed push: its +y face near y = 0.20; the mug (radius 3.5 cm) 1.5 cm beyond.
MUG_Y = 0.25
TRUTH = Perturbation(friction_scale={"block": 0.2, "mug": 0.2}, mass_scale={"mug": 0.3})


def believed_scene():
    s = make_scene()
    mug = replace(s.objects[MUG], pose=Pose.of((0.5, MUG_Y, 0.05)))
    return replace(s, objects=[s.objects[BLOCK], mug, s.objects[CAN]])


class SpyReplanner:
    """The pipeline's replan closure (Planner.replan, then the pipeline's conversion), recording each call."""

    def __init__(self, planner: Planner):
        self.planner = planner
        self.calls: list[tuple[int, object, int, object]] = []

    def __call__(self, vertex, observed, paid):
        res = self.planner.replan(vertex, observed, paid)
        self.calls.append((vertex, observed, paid, res))
        return to_execution_plan(res) if res.found else None


def hand_risk(mask: int) -> float:
    return float(sum(RISKS[i] for i in range(len(RISKS)) if mask >> i & 1))


@pytest.fixture(scope="module")
def episode():
    scene = believed_scene()
    roadmap = hand_roadmap(vertex_configs(), list(zip(ROUTE, ROUTE[1:])), ROUTE[0], ROUTE[-1])
    opts = PlannerOptions(
        graph="roadmap",
        cache_dir=None,
        rollout=RolloutOptions(robot=RobotSettings(speed_factor=SPEED)),
        search=planner_search_options(heuristic="certain"),
    )
    with Planner(scene, np.array(RISKS), opts, roadmap=roadmap) as planner:
        first = planner.plan()
        backend = SimulatedBackend(scene, perturbation=TRUTH)
        replanner = SpyReplanner(planner)
        executor = Executor(
            backend, RISKS, scene.object_names, ExecutorOptions(robot=RobotSettings(speed_factor=SPEED))
        )
        report = executor.run(to_execution_plan(first), replanner, start_arrangement=scene.arrangement())
        yield scene, first, report, replanner, backend


def test_the_plan_predicts_only_the_block(episode):
    _, first, _, _, _ = episode
    res = first.search
    assert res.status == "optimal" and res.path == ROUTE
    predicted = 0
    for a, b in zip(res.direct, res.cascade):
        predicted |= a | b
    assert predicted == 1 << BLOCK and res.cost == RISKS[BLOCK]


def test_replan_gets_the_unpredicted_displaced_object_as_paid(episode):
    scene, first, report, replanner, backend = episode
    assert report.status == "reached_goal" and report.final_vertex == ROUTE[-1]
    assert len(report.replans) == 1 and len(replanner.calls) == 1
    vertex, observed, paid, _ = replanner.calls[0]
    assert vertex == 2 and report.replans[0].after_edge == 1
    # the mug is out of tolerance in the observation the replan starts from, though no plan predicted it
    moved = observed.displaced_mask(scene.arrangement(), POS_TOL, ROT_TOL)
    assert moved[MUG] and moved[BLOCK] and not moved[CAN]
    assert paid == (1 << BLOCK) | (1 << MUG), list(bits(paid))
    assert report.replans[0].paid == paid


def test_the_new_plan_does_not_charge_the_paid_objects_again(episode):
    _, _, _, replanner, _ = episode
    _, _, paid, res = replanner.calls[0]
    assert res.search.status == "optimal" and res.search.path == ROUTE[2:]
    newly = 0
    for a, b in zip(res.search.direct, res.search.cascade):
        newly |= a | b
    # pay-once from the replan's paid set: only objects outside it are charged
    assert res.search.cost == hand_risk(newly & ~paid) == 0.0
    assert res.search.paid & paid == paid


def test_realized_risk_counts_each_displaced_object_once(episode):
    scene, _, report, _, backend = episode
    truth = backend.world.get_arrangement(backend.data).displaced_mask(scene.arrangement(), POS_TOL, ROT_TOL)
    assert np.nonzero(truth)[0].tolist() == [BLOCK, MUG]
    assert report.displaced == (1 << BLOCK) | (1 << MUG)
    assert report.displaced_names == ["block", "mug"]
    assert report.realized_risk == RISKS[BLOCK] + RISKS[MUG]
