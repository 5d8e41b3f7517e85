import math

import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.rerun_log import RerunLog, RerunTarget, read_rrd_entities
from casco_robot.robot import default_robot
from casco_robot.scene import Arrangement
from casco_robot.timing import Limits, check_limits
from execution.backend import BackendError
from execution.executor import ExecutionError, Executor, ExecutorOptions, Plan
from execution.sim_backend import Perturbation, SimOptions, SimulatedBackend
from tests.execution.helpers import POS_TOL, RISKS, ROT_TOL, RemainingPathReplanner, Rollout, make_scene, vertex_configs

ROUTE = [0, 1, 2, 3]


class Recording:
    """Wraps a backend and keeps every trajectory it was sent and every call, in order."""

    def __init__(self, backend):
        self.backend = backend
        self.trajectories = []
        self.calls = []

    def read_joints(self):
        return self.backend.read_joints()

    def follow(self, trajectory):
        self.calls.append("follow")
        self.trajectories.append(trajectory)
        self.backend.follow(trajectory)

    def stop(self):
        self.calls.append("stop")
        self.backend.stop()

    def observe_arrangement(self):
        return self.backend.observe_arrangement()

    def move_to(self, q, speed_factor=0.2):
        self.backend.move_to(q, speed_factor)


@pytest.fixture(scope="module")
def believed():
    scene = make_scene()
    x0 = scene.arrangement()
    rollout = Rollout(scene, vertex_configs(), x0)
    return scene, x0, rollout, rollout.plan(ROUTE, x0)


def assert_within_panda_limits_at_1khz(trajectories):
    for tr in trajectories:
        t, q, qd, qdd, qddd = tr.sample_rate(1000.0)
        assert check_limits(q, qd, qdd, qddd, Limits.panda(1.0)) == []
        assert np.all(np.abs(np.diff(q, axis=0)) <= Limits.panda(1.0).velocity * np.diff(t)[:, None] * (1 + 1e-9))


def ground_truth_displaced(backend: SimulatedBackend, x0: Arrangement) -> list[int]:
    x = backend.world.get_arrangement(backend.data)
    return np.nonzero(x.displaced_mask(x0, POS_TOL, ROT_TOL))[0].tolist()


def test_unperturbed_world_never_replans_and_matches_prediction_within_5mm(believed, tmp_path):
    scene, x0, rollout, plan = believed
    assert plan.direct[1] & 1, "the push edge must displace the block in the prediction"
    backend = Recording(SimulatedBackend(scene))
    replanner = RemainingPathReplanner(rollout, ROUTE)
    rrd = tmp_path / "exec.rrd"
    log = RerunLog(RerunTarget("save", str(rrd)))
    log.log_scene(scene)
    report = Executor(backend, RISKS, scene.object_names, rerun=log, robot=default_robot()).run(plan, replanner)
    log.close()
    assert report.status == "reached_goal" and report.replans == [] and replanner.calls == []
    assert [e.edge for e in report.edges] == [(0, 1), (1, 2), (2, 3)] and report.final_vertex == 3
    dp, _ = report.final_arrangement.deviation(plan.predicted[-1])
    assert dp.max() < 0.005, dp
    assert max(e.position_error for e in report.edges) < 0.005
    # the block really was pushed (more than the displacement tolerance), nothing else
    assert report.displaced_names == ["block"] and report.realized_risk == RISKS[0]
    assert ground_truth_displaced(backend.backend, x0) == [0]
    assert_within_panda_limits_at_1khz(backend.trajectories)
    assert math.isclose(report.execution_time, sum(e.duration for e in report.edges))
    entities = read_rrd_entities(rrd)
    assert "time" in entities["/execution/events"] and "time" in entities["/execution/observed"]
    assert any(e.startswith("/world/robot/") and "time" in tl for e, tl in entities.items())


def test_slippery_block_triggers_replan_and_the_goal_is_still_reached(believed):
    scene, x0, rollout, plan = believed
    sim = SimulatedBackend(scene, perturbation=Perturbation(friction_scale={"block": 0.2}))
    backend = Recording(sim)
    replanner = RemainingPathReplanner(rollout, ROUTE)
    report = Executor(backend, RISKS, scene.object_names).run(plan, replanner)
    assert report.status == "reached_goal" and report.final_vertex == 3
    assert len(report.replans) == 1
    rp = report.replans[0]
    assert rp.object_name == "block" and rp.position_error > 0.02 and rp.vertex == 2 and rp.after_edge == 1
    assert "block is" in rp.reason and "cm" in rp.reason
    vertex, observed, paid = replanner.calls[0]
    assert vertex == 2 and paid & 1  # the pushed block is paid for in the new plan
    assert observed.max_deviation(plan.predicted[1])[0] > 0.02
    # after replanning from the observed state, the prediction holds again
    assert report.edges[-1].position_error < 0.005
    truth = ground_truth_displaced(sim, x0)
    assert report.displaced == sum(1 << i for i in truth)
    assert report.realized_risk == pytest.approx(sum(RISKS[i] for i in truth))
    assert_within_panda_limits_at_1khz(backend.trajectories)


def test_backend_fault_mid_edge_stops_cleanly_with_no_further_commands(believed):
    scene, _, rollout, plan = believed
    sim = SimulatedBackend(scene, SimOptions(fail_on_edge=1))
    backend = Recording(sim)
    with pytest.raises(ExecutionError, match=r"backend failed on edge 1->2 .*injected fault") as err:
        Executor(backend, RISKS, scene.object_names).run(plan, RemainingPathReplanner(rollout, ROUTE))
    assert backend.calls == ["follow", "follow", "stop"]  # the faulting edge, then stop, then nothing
    assert sim.follow_calls == 2 and sim.faulted
    report = err.value.report
    assert report.status == "fault" and len(report.edges) == 1 and report.final_vertex == 1
    with pytest.raises(BackendError, match="fault state"):
        sim.move_to(vertex_configs()[2])


def test_replan_limit_no_plan_and_discrepancy_at_the_goal(believed):
    scene, x0, rollout, plan = believed
    # a plan that predicts the block never moves: the push looks like a discrepancy
    wrong = Plan(plan.vertices, plan.vertex_configs, [x0, x0, x0], plan.direct, plan.cascade)
    report = Executor(SimulatedBackend(scene), RISKS, options=ExecutorOptions(max_replans=0)).run(
        wrong, lambda v, x, z: pytest.fail("replanned")
    )
    assert report.status == "replan_limit" and report.replans == [] and "0 allowed replans are used up" in report.error
    assert report.final_vertex == 2 and len(report.edges) == 2
    report = Executor(SimulatedBackend(scene), RISKS).run(wrong, lambda v, x, z: None)
    assert report.status == "no_plan" and report.replans[0].new_plan_edges is None and report.final_vertex == 2
    assert report.realized_risk == RISKS[0]

    def stubborn(vertex, observed, paid):  # keeps predicting the start arrangement
        n = len(ROUTE) - 1 - ROUTE.index(vertex)
        return Plan(ROUTE[ROUTE.index(vertex) :], plan.vertex_configs, [x0] * n, [0] * n, [0] * n)

    # the stubborn plan is off again after its last edge: at the goal that is recorded, not replanned
    report = Executor(SimulatedBackend(scene), RISKS, options=ExecutorOptions(max_replans=1)).run(wrong, stubborn)
    assert report.status == "reached_goal" and len(report.replans) == 1 and report.edges[-1].position_error > 0.02


def test_bad_inputs_are_named(believed):
    scene, x0, _, plan = believed
    q = vertex_configs()
    with pytest.raises(ConfigError, match="3 edges but 2 entries in 'predicted'"):
        Plan([0, 1, 2, 3], q, [x0, x0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(ConfigError, match=r"vertices \[7\]"):
        Plan([0, 7], q, [x0], [0], [0])
    with pytest.raises(ConfigError, match="risks"):
        Executor(SimulatedBackend(scene), [1.0, -1.0, 0.0])
    backend = SimulatedBackend(scene)
    backend.reset(q[2])
    with pytest.raises(ExecutionError, match="from the plan's first vertex 0"):
        Executor(backend, RISKS).run(plan, lambda v, x, z: None)
    assert backend.executed == 0


def test_plan_edge_beyond_the_joint_limits_is_refused_before_anything_moves(believed):
    scene, x0, _, plan = believed
    q = vertex_configs().copy()
    q[1, 3] = 0.5  # joint 4's upper limit is -0.0698
    bad = Plan(plan.vertices, q, plan.predicted, plan.direct, plan.cascade)
    sim = SimulatedBackend(scene)
    backend = Recording(sim)
    qpos = sim.data.qpos.copy()
    with pytest.raises(ExecutionError, match=r"edge 0->1 refused: .*joints \[4\]") as err:
        Executor(backend, RISKS).run(bad, lambda v, x, z: None)
    assert backend.calls == [] and sim.executed == 0 and np.array_equal(sim.data.qpos, qpos) and sim.time == 0.0
    assert err.value.report.status == "fault" and err.value.report.edges == []


class Deflecting(Recording):
    """After the first edge the arm is left ``offset`` rad off on joint 7, as a contact holding the hand would."""

    def __init__(self, backend, offset):
        super().__init__(backend)
        self.offset = offset

    def follow(self, trajectory):
        super().follow(trajectory)
        if len(self.trajectories) == 1:
            q = self.backend.read_joints()
            q[6] += self.offset
            self.backend.move_to(q, 0.5)


def test_edge_after_a_deflection_starts_from_the_measured_joints(believed):
    scene, x0, rollout, plan = believed
    backend = Deflecting(SimulatedBackend(scene), 0.058)
    report = Executor(backend, RISKS).run(plan, RemainingPathReplanner(rollout, ROUTE))
    assert report.status == "reached_goal", report.error
    assert abs(report.edges[1].start_offset - 0.058) < 2e-3 and report.edges[0].start_offset == 0.0
    q_meas = backend.trajectories[1].sample(np.array([0.0]))[0][0]
    assert abs(q_meas[6] - (vertex_configs()[1][6] + 0.058)) < 2e-3  # the second edge began where the arm was
    assert np.abs(backend.read_joints() - vertex_configs()[3]).max() < 2e-3
    assert_within_panda_limits_at_1khz(backend.trajectories)
    # farther off than the re-sync tolerance: refused with the offset named, nothing more sent
    backend = Deflecting(SimulatedBackend(scene), 0.058)
    with pytest.raises(ExecutionError, match=r"0\.05\d+ rad from its start vertex 1 \(re-sync tolerance 0\.05 rad\)"):
        Executor(backend, RISKS, options=ExecutorOptions(resync_tolerance=0.05)).run(
            plan, RemainingPathReplanner(rollout, ROUTE)
        )
    assert len(backend.trajectories) == 1
    with pytest.raises(ConfigError, match="resync_tolerance"):
        ExecutorOptions(resync_tolerance=0.0)


class Observation:
    def __init__(self, arrangement, lost):
        self.arrangement, self.lost = arrangement, lost


def test_an_object_the_observer_lost_is_paid_in_the_replan_and_the_realized_risk(believed):
    scene, x0, rollout, plan = believed
    sim = SimulatedBackend(scene, perturbation=Perturbation(friction_scale={"block": 0.2}))

    def observer(predicted, clock):  # ground truth, but the can (object 2) reported lost after every edge
        x = sim.world.get_arrangement(sim.data)
        return x if predicted is None else Observation(x, 0b100)

    replanner = RemainingPathReplanner(rollout, ROUTE)
    report = Executor(sim, RISKS, scene.object_names, observer=observer).run(plan, replanner)
    # losing the can is a replan of its own (its pose is no observation); the slippery block is the second
    assert report.status == "reached_goal" and [r.cause for r in report.replans] == ["lost", "discrepancy"]
    assert report.replans[0].lost_names == ("can",) and report.replans[0].after_edge == 0
    assert "the camera lost can" in report.replans[0].reason
    # the can never moved (it is within tolerance where the observer last had it), yet it is paid
    assert report.replans[0].paid & 0b100 and replanner.calls[0][2] & 0b100
    # this observer says lost, not vanished: the replanner is not told to leave the can out
    assert report.replans[0].absent == 0
    assert report.lost == 0b100 and "can" in report.displaced_names
    assert report.realized_risk == pytest.approx(RISKS[0] + RISKS[2])
    assert all(e.lost == 0b100 for e in report.edges)
