"""Camera tracking between edges: poses from the simulated camera rendering the true world (never ground truth)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from casco_robot.geometry import axis_angle_quat, quat_multiply
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement, MovableObject, Pose, Shape
from execution.executor import Executor
from execution.sim_backend import Perturbation, SimulatedBackend
from perception.observer import CameraObserver, simulated_capture
from perception.segmentation import segment_frames
from perception.simcamera import SimulatedCamera
from perception.tracking import ObjectTracker
from tests.execution.helpers import RISKS, RemainingPathReplanner, Rollout, make_scene, vertex_configs

ROUTE = [0, 1, 2, 3]


class BlindBackend:
    """The simulated robot with its ground-truth observation taken away: only the camera can see."""

    def __init__(self, sim):
        self.sim = sim

    def read_joints(self):
        return self.sim.read_joints()

    def follow(self, trajectory):
        self.sim.follow(trajectory)

    def stop(self):
        self.sim.stop()

    def move_to(self, q, speed_factor=0.2):
        self.sim.move_to(q, speed_factor)

    def observe_arrangement(self):
        pytest.fail("the executor asked the backend for ground truth")


@pytest.fixture(scope="module")
def setup():
    scene = make_scene()
    camera = SimulatedCamera(seed=1)
    supports = segment_frames(camera.render(scene)).supports
    return scene, camera, supports


def test_camera_observed_slip_triggers_a_replan_and_the_goal_is_reached(setup):
    scene, camera, supports = setup
    x0 = scene.arrangement()
    rollout = Rollout(scene, vertex_configs(), x0)
    plan = rollout.plan(ROUTE, x0)
    sim = SimulatedBackend(scene, perturbation=Perturbation(friction_scale={"block": 0.2}))
    render = simulated_capture(camera, sim)
    truths = []

    def capture():  # the camera's frame; the truth is kept aside only to grade the estimate
        truths.append(sim.world.get_arrangement(sim.data))
        return render()

    observer = CameraObserver(ObjectTracker(scene, supports), capture, joints=sim.read_joints)  # the arm is in view
    replanner = RemainingPathReplanner(rollout, ROUTE)
    report = Executor(BlindBackend(sim), RISKS, scene.object_names, observer=observer).run(
        plan, replanner, start_arrangement=x0
    )
    assert report.status == "reached_goal" and report.final_vertex == 3
    assert (
        len(report.replans) == 1
        and report.replans[0].object_name == "block"
        and report.replans[0].position_error > 0.03
    )
    # the replan started from what the camera saw, and that was where the block really was
    vertex, observed, paid = replanner.calls[0]
    assert vertex == 2 and observed == observer.observations[1].arrangement and paid & 1
    for ob, truth in zip(observer.observations, truths):
        dp, _ = truth.deviation(ob.arrangement)
        assert dp.max() < 0.004, dp
    truth = sim.world.get_arrangement(sim.data)
    dp, _ = truth.deviation(report.final_arrangement)
    assert dp.max() < 0.004, dp
    assert len(observer.observations) == 3 and all(
        o.status == "tracked" for ob in observer.observations for o in ob.objects
    )
    assert all(ob.events() == [] for ob in observer.observations)  # the arm's points were masked


def test_static_scene_is_tracked_within_3mm_and_nothing_is_reported(setup):
    scene, camera, supports = setup
    tracker = ObjectTracker(scene, supports)
    obs = tracker.observe(camera.render(scene), scene.arrangement())
    dp, dr = obs.arrangement.deviation(scene.arrangement())
    assert dp.max() < 0.003 and dr.max() < math.radians(2.0), (dp, dr)
    assert obs.events() == [] and obs.seconds < 2.0


def test_vanished_fallen_and_appeared_objects_are_reported(setup):
    scene, camera, supports = setup
    tracker = ObjectTracker(scene, supports)
    x = scene.arrangement()
    pos, quat = x.positions.copy(), x.quaternions.copy()
    pos[2] = (0.75, -0.2, -1.0)  # the can is gone (fell off the table, out of view)
    quat[1] = quat_multiply(axis_angle_quat((1.0, 0.0, 0.0), math.pi / 2), quat[1])  # the mug lies on its side
    pos[1] = (0.5, 0.30, 0.035)
    true = scene.with_arrangement(Arrangement(pos, quat))
    sponge = MovableObject("sponge", "sponge", [Shape.box((0.045, 0.03, 0.02))], Pose.of((0.65, 0.15, 0.02)), 0.02)
    true = replace(true, objects=[*true.objects, sponge])
    obs = tracker.observe(camera.render(true), x)
    status = {o.name: o.status for o in obs.objects}
    assert status == {"block": "tracked", "mug": "fell", "can": "vanished"}, status
    assert len(obs.appeared) == 1 and np.linalg.norm(np.array(obs.appeared[0].centroid[:2]) - (0.65, 0.15)) < 0.02
    assert "can vanished" in obs.events() and "mug fell" in obs.events()
    dp, _ = obs.arrangement.deviation(Arrangement(pos, quat))
    assert dp[0] < 0.003 and dp[1] < 0.01, dp


def _hand_at(p, seed):
    from casco_robot.robot import default_robot

    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return default_robot().ik(T, seeds=[seed])


def test_the_camera_sees_the_arm_and_the_tracker_masks_its_points(setup):
    scene, camera, supports = setup
    x = scene.arrangement()
    q = _hand_at((0.5, -0.065, 0.03), vertex_configs()[1])  # the hand touching the block's -y face
    with_arm, without = camera.render(scene, arm_q=q), camera.render(scene)
    in_front = (with_arm.depth > 0) & (without.depth > 0) & (with_arm.depth < without.depth - 0.03)  # beyond noise
    assert ((with_arm.depth > 0) & (without.depth == 0)).sum() + in_front.sum() > 5000
    assert in_front.sum() > 1000 and (with_arm.instance_ids[in_front] == -1).all()  # the arm is no object
    # not masked, the arm is an unknown object; masked, nothing is reported and the poses hold
    seen = ObjectTracker(scene, supports).observe(with_arm, x)
    assert any("appeared" in e for e in seen.events()), seen.events()
    masked = ObjectTracker(scene, supports).observe(with_arm, x, arm_q=q)
    assert masked.events() == [] and all(o.status == "tracked" for o in masked.objects)
    dp, _ = masked.arrangement.deviation(x)
    assert dp.max() < 0.003, dp
    # the block gone and the hand where it stood: only the block's loss is reported
    pos = x.positions.copy()
    pos[0] = (0.5, 0.0, -1.0)
    gone = scene.with_arrangement(Arrangement(pos, x.quaternions))
    q = _hand_at((0.5, 0.0, 0.03), vertex_configs()[2])
    frame = camera.render(gone, arm_q=q)
    assert any("appeared" in e for e in ObjectTracker(scene, supports).observe(frame, x).events())
    masked = ObjectTracker(scene, supports).observe(frame, x, arm_q=q)
    assert masked.objects[0].n_points == 0 and masked.events() == ["block vanished"] and masked.lost == 1


def test_an_object_pushed_beyond_the_search_radius_is_found_again(setup):
    scene, camera, supports = setup
    x = scene.arrangement()
    pos, quat = x.positions.copy(), x.quaternions.copy()
    pos[0] = (0.55, -0.25, 0.035)  # the block 26 cm from where the prior has it, turned 0.3 rad
    quat[0] = quat_multiply(axis_angle_quat((0.0, 0.0, 1.0), 0.3), quat[0])
    moved = Arrangement(pos, quat)
    tracker = ObjectTracker(scene, supports)
    assert np.linalg.norm(pos[0, :2] - x.positions[0, :2]) > tracker.options.search_radius
    obs = tracker.observe(camera.render(scene.with_arrangement(moved)), x)
    assert [o.status for o in obs.objects] == ["tracked"] * 3 and obs.events() == []
    dp, dr = obs.arrangement.deviation(moved)
    assert dp.max() < 0.008 and dr.max() < math.radians(3.0), (dp, dr)  # within the displacement tolerance
    # gone from the table: no other cluster is taken for it
    pos[0] = (0.5, 0.0, -1.0)
    obs = ObjectTracker(scene, supports).observe(camera.render(scene.with_arrangement(Arrangement(pos, quat))), x)
    assert obs.events() == ["block vanished"]


class Vanishing(BlindBackend):
    """After the first edge the can is gone from the table (out of view, held still far away)."""

    def __init__(self, sim):
        super().__init__(sim)
        self.edges = 0

    def follow(self, trajectory):
        super().follow(trajectory)
        self.edges += 1
        if self.edges == 1:
            w, d = self.sim.world, self.sim.data
            body = w.object_body[2]
            w.model.body_gravcomp[body] = 1.0
            adr, dof = w.object_qpos_adr[2], w.object_dof_adr[2]
            d.qpos[adr : adr + 3] = (3.0, 0.0, -1.0)
            d.qvel[dof : dof + 6] = 0.0


def test_an_object_the_camera_loses_during_execution_is_paid(setup):
    scene, camera, supports = setup
    x0 = scene.arrangement()
    rollout = Rollout(scene, vertex_configs(), x0)
    plan = rollout.plan(ROUTE, x0)
    sim = SimulatedBackend(scene, perturbation=Perturbation(friction_scale={"block": 0.2}))
    observer = CameraObserver(ObjectTracker(scene, supports), simulated_capture(camera, sim), joints=sim.read_joints)
    replanner = RemainingPathReplanner(rollout, ROUTE)
    report = Executor(Vanishing(sim), RISKS, scene.object_names, observer=observer).run(
        plan, replanner, start_arrangement=x0
    )
    # the vanishing is a replan of its own, with the can left out; the slippery block's push is the second
    assert report.status == "reached_goal" and [r.cause for r in report.replans] == ["lost", "discrepancy"]
    assert [o.status for o in observer.observations[0].objects] == ["tracked", "tracked", "vanished"]
    assert replanner.extras[0] == {"absent": 0b100} and report.replans[0].absent == 0b100
    # the can's estimate stays where it stood (within tolerance of the start), yet it is paid
    assert replanner.calls[0][2] & 0b100 and report.lost == 0b100
    assert report.realized_risk == pytest.approx(RISKS[0] + RISKS[2])


def test_a_camera_observed_vanishing_triggers_a_replan_without_the_ghost_and_the_goal_is_reached(setup):
    """Nothing else differs from the belief: the can leaving the table is the only surprise, seen only by
    the simulated camera. Without the lost-object trigger the run would follow the old plan (the
    can's estimate is its prior, so no discrepancy fires) and this test fails on the replans."""
    from execution.executor import ExecutorOptions
    from execution.replanning import PlannerReplanner, execution_plan
    from planning.planner import Planner, PlannerOptions, planner_search_options
    from planning.rollout import RolloutOptions
    from tests.execution.helpers import SPEED
    from tests.planning.test_search_mujoco import hand_roadmap

    scene, camera, supports = setup
    x0 = scene.arrangement()
    roadmap = hand_roadmap(vertex_configs(), list(zip(ROUTE, ROUTE[1:])), ROUTE[0], ROUTE[-1])
    opts = PlannerOptions(
        cache_dir=None,
        rollout=RolloutOptions(robot=RobotSettings(speed_factor=SPEED)),
        search=planner_search_options(heuristic="certain"),
    )
    opts.graph = "roadmap"
    with Planner(scene, np.array(RISKS), opts, roadmap=roadmap) as planner, PlannerReplanner(planner) as replanner:
        first = planner.plan()
        assert first.path == ROUTE
        sim = SimulatedBackend(scene)
        observer = CameraObserver(
            ObjectTracker(scene, supports), simulated_capture(camera, sim), joints=sim.read_joints
        )
        executor = Executor(
            Vanishing(sim),
            RISKS,
            scene.object_names,
            ExecutorOptions(robot=RobotSettings(speed_factor=SPEED)),
            observer=observer,
        )
        report = executor.run(execution_plan(first), replanner, start_arrangement=x0)
        assert report.status == "reached_goal" and report.final_vertex == ROUTE[-1], report.error
        assert [o.status for o in observer.observations[0].objects] == ["tracked", "tracked", "vanished"]
        assert [(r.cause, r.after_edge, r.absent) for r in report.replans] == [("lost", 0, 0b100)]
        assert report.edges[0].position_error < 0.02  # no discrepancy: the lost can alone triggered it
        vertex, observed, paid, absent, blocked, res = replanner.calls[0]
        assert vertex == 1 and absent == 0b100 and paid & 0b100 and blocked == ()
        # the replan's scene has no can at all (not a ghost at its old pose), the same roadmap and X0
        (sub,) = replanner.reduced_planners.values()
        assert list(sub.scene.object_names) == ["block", "mug"] and sub.roadmap is planner.roadmap
        assert sub.model.start_arrangement == Arrangement(x0.positions[:2], x0.quaternions[:2])
        # the push still charges the block, once; the can is neither in the scene nor charged
        assert paid == 0b100 and res.found and res.search.path == ROUTE[1:] and res.search.cost == RISKS[0]
        # mapped back to the full scene, the can is held where it was observed, so it raises no discrepancy
        plan = replanner(vertex, observed, paid, absent=absent)
        assert all(np.array_equal(x.positions[2], observed.positions[2]) for x in plan.predicted)
        assert plan.cascade == [0, 0] and plan.direct[0] == 0b1  # the push's A_e, in the full scene's bits
        assert report.lost == 0b100 and report.realized_risk == pytest.approx(RISKS[0] + RISKS[2])


def test_a_registration_on_a_remnant_of_the_object_is_relocalised(setup):
    """The block pushed 7.75 cm along +x (towards the camera) with the prior where it stood: ICP from the
    prior holds on to the few points of its top face that still lie on the prior's (under 25 % of the
    voxels it showed; its own shadow hides the table there, so the camera never sees past the model and
    the block is not lost), and stays 1-3 cm off or takes it for a fall. Fewer points than ``weak_fit``
    of those the block showed before sends it to the search, which finds the place that explains the
    depth. Each branch renders through its own camera of the same seed, so both see the same frames."""
    from perception.tracking import TrackingOptions

    scene, _, supports = setup
    x = scene.arrangement()
    pos = x.positions.copy()
    pos[0] += (0.0775, 0.0, 0.0)
    moved = Arrangement(pos, x.quaternions.copy())
    for seed in (2, 4, 6):
        results = {}
        for weak_fit in (0.0, TrackingOptions().weak_fit):
            camera = SimulatedCamera(seed=seed)
            tracker = ObjectTracker(scene, supports, TrackingOptions(weak_fit=weak_fit))
            tracker.observe(camera.render(scene), x)  # the voxels the block shows, standing where it was
            seen = int(tracker.seen[0])
            obs = tracker.observe(camera.render(scene.with_arrangement(moved)), x)
            o = obs.objects[0]
            results[weak_fit] = (o.status, float(obs.arrangement.deviation(moved)[0][0]), o.n_points, seen)
        status, err, kept, seen = results[0.0]
        assert kept < 0.25 * seen, results  # the registration really sits on a remnant
        assert status != "tracked" or err > 0.01, results  # without relocalisation: a wrong place or a false fall
        status, err, _, _ = results[TrackingOptions().weak_fit]
        assert status == "tracked" and err < 0.003, results
