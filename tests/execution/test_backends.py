import sys

import numpy as np
import pytest

from casco_robot.errors import ConfigError, TrajectoryError
from casco_robot.robot import A_MAX, J_MAX, Q_HOME, V_MAX
from casco_robot.timing import EdgeTrajectory, Limits, check_limits, time_edge
from execution.backend import BackendError, RobotBackend, validate_trajectory
from execution.franka_backend import FrankaBackend, FrankaOptions, FrankaUnavailable
from execution.sim_backend import Perturbation, SimOptions, SimulatedBackend, perturb_scene
from tests.execution import fake_pylibfranka
from tests.execution.helpers import make_scene, vertex_configs


def too_fast(q0, q1) -> EdgeTrajectory:
    """A Ruckig-timed edge under twice the Panda's velocity limit (and 4x/8x acceleration/jerk)."""
    return EdgeTrajectory(q0, q1, Limits(V_MAX * 2.0, A_MAX * 4.0, J_MAX * 8.0))


def sim_state(b: SimulatedBackend):
    return b.data.qpos.copy(), b.data.qvel.copy(), b.data.ctrl.copy(), b.data.time


def test_validation_returns_1khz_samples_within_limits_and_names_violations():
    q0 = vertex_configs()[0]
    t, q, qd, qdd, qddd = validate_trajectory(time_edge(q0, q0 + 0.3, 1.0), q0)
    assert np.allclose(np.diff(t)[:-1], 1e-3) and check_limits(q, qd, qdd, qddd, Limits.panda(1.0)) == []
    with pytest.raises(TrajectoryError, match="violates the Panda limits: velocity"):
        validate_trajectory(too_fast(q0, q0 + 0.8), q0)
    with pytest.raises(TrajectoryError, match=r"joints \[2\]"):
        off = q0.copy()
        off[1] += 0.05
        validate_trajectory(time_edge(off, q0, 0.5), q0)


def test_sim_backend_refuses_violating_or_misplaced_trajectory_before_moving():
    scene = make_scene()
    b = SimulatedBackend(scene)
    assert isinstance(b, RobotBackend)
    q0 = b.read_joints()
    before = sim_state(b)
    with pytest.raises(TrajectoryError, match="velocity"):
        b.follow(too_fast(q0, q0 + np.array([0.8, -0.5, 0.6, 0.5, 0.8, 0.5, 0.8])))
    with pytest.raises(TrajectoryError, match="away from the current joints"):
        b.follow(time_edge(Q_HOME, q0, 0.5))
    after = sim_state(b)
    for x, y in zip(before, after):
        assert np.array_equal(x, y)  # not one physics step taken
    assert b.executed == 0 and b.follow_calls == 2
    b.move_to(q0 + 0.05)  # still usable, and move_to starts from the measured joints
    assert np.abs(b.read_joints() - (q0 + 0.05)).max() < 2e-3


def test_injected_fault_mid_edge_then_refusal_until_reset():
    scene = make_scene()
    q = vertex_configs()
    b = SimulatedBackend(scene, SimOptions(fail_on_edge=1, fail_at_fraction=0.5))
    b.follow(time_edge(q[0], q[1], 0.5))
    tr = time_edge(q[1], q[2], 0.5)
    with pytest.raises(BackendError, match=r"injected fault .* into trajectory #1"):
        b.follow(tr)
    assert b.faulted
    # stopped mid-edge: the arm is strictly between the edge's endpoints
    s = (b.read_joints() - q[1]) @ (q[2] - q[1]) / np.dot(q[2] - q[1], q[2] - q[1])
    assert 0.2 < s < 0.8
    with pytest.raises(BackendError, match="fault state"):
        b.follow(time_edge(b.read_joints(), q[2], 0.5))
    assert b.executed == 2
    b.reset()
    b.follow(time_edge(q[0], q[1], 0.5))
    assert b.faulted is None and np.abs(b.read_joints() - q[1]).max() < 2e-3


def test_fault_after_time_budget():
    q = vertex_configs()
    b = SimulatedBackend(make_scene(), SimOptions(fail_after_s=0.3))
    with pytest.raises(BackendError, match="injected fault 0.300 s into trajectory #0"):
        b.follow(time_edge(q[0], q[1], 0.5))


def test_perturbation_applies_scales_and_noise_and_names_bad_objects():
    scene = make_scene()
    true = perturb_scene(
        scene, Perturbation(mass_scale={"mug": 3.0}, friction_scale={"block": 0.5}, position_noise=0.01, seed=4)
    )
    assert true.objects[1].mass == pytest.approx(0.9) and true.objects[0].friction == pytest.approx(0.3)
    assert true.objects[2].mass == scene.objects[2].mass
    dp, _ = true.arrangement().deviation(scene.arrangement())
    assert np.all(dp > 0) and np.all(dp < 0.05)
    assert np.allclose(true.arrangement().positions[:, 2], scene.arrangement().positions[:, 2])
    again = perturb_scene(
        scene, Perturbation(mass_scale={"mug": 3.0}, friction_scale={"block": 0.5}, position_noise=0.01, seed=4)
    )
    assert again.arrangement() == true.arrangement()
    rnd = perturb_scene(scene, Perturbation(random_mass_scale=(0.5, 2.0), seed=1))
    ratios = [a.mass / b.mass for a, b in zip(rnd.objects, scene.objects)]
    assert all(0.5 <= r <= 2.0 for r in ratios) and len(set(ratios)) == 3
    with pytest.raises(ConfigError, match="unknown object 'vase'.*block"):
        perturb_scene(scene, Perturbation(mass_scale={"vase": 2.0}))
    with pytest.raises(ConfigError, match=r"friction_scale\['block'\] must be > 0"):
        perturb_scene(scene, Perturbation(friction_scale={"block": 0.0}))


def test_observer_hook_replaces_ground_truth():
    scene = make_scene()
    seen = []
    b = SimulatedBackend(scene, observer=lambda world, data: seen.append(data.time) or None)
    assert b.observe_arrangement() is None and seen == [0.0]


# ----------------------------------------------------------------------------- Franka backend


def test_franka_backend_without_pylibfranka_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pylibfranka", None)  # makes `import pylibfranka` raise ImportError
    with pytest.raises(FrankaUnavailable, match=r"pylibfranka is not installed: pip install casco-robot\[franka\]"):
        FrankaBackend("172.16.0.2")


def test_franka_backend_with_no_robot_at_the_address_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "pylibfranka", fake_pylibfranka.make_module({}))
    with pytest.raises(
        FrankaUnavailable, match=r"no Franka robot reachable at address '10.0.0.7'.*NetworkException.*refused"
    ):
        FrankaBackend("10.0.0.7")


def _franka(q, fail_after=None, fail_with=None):
    arm = fake_pylibfranka.FakeArm(q, fail_after, fail_with)
    return FrankaBackend(
        "robot", FrankaOptions(realtime="ignore"), module=fake_pylibfranka.make_module({"robot": arm})
    ), arm


def test_franka_streams_limit_respecting_1khz_commands_from_the_measured_joints():
    q = vertex_configs()
    measured = q[1] + 1e-3  # the arm sits a little off the vertex
    fb, arm = _franka(measured)
    tr = time_edge(q[1], q[2], 0.5)
    fb.follow(tr)
    cmds = np.array(arm.written)
    assert arm.motions_started == 1 and len(cmds) == len(tr.times(1000.0))
    assert np.array_equal(cmds[0], measured)  # no jump at the start
    assert np.allclose(cmds[-1], q[2], atol=1e-12) and arm.finished_flags[-1] and not any(arm.finished_flags[:-1])
    v = np.diff(cmds, axis=0) / 1e-3
    a = np.diff(v, axis=0) / 1e-3
    assert np.all(np.abs(v) <= V_MAX) and np.all(np.abs(a) <= A_MAX * 1.01)
    # the stream is the timed edge plus the start offset blended out along the path parameter
    t = tr.times(1000.0)
    s = tr.path_parameter(t)[0]
    assert np.allclose(cmds, tr.sample(t)[0] + np.outer(1 - s, measured - q[1]), atol=1e-12, rtol=0)


def test_franka_refuses_violating_trajectory_before_starting_control():
    q = vertex_configs()
    fb, arm = _franka(q[0])
    with pytest.raises(TrajectoryError, match="velocity"):
        fb.follow(too_fast(q[0], q[0] + np.array([0.8, -0.5, 0.6, 0.5, 0.8, 0.5, 0.8])))
    assert arm.motions_started == 0 and arm.written == [] and np.array_equal(arm.q, q[0])


def test_franka_control_exception_stops_and_refuses_further_motion():
    q = vertex_configs()
    fb, arm = _franka(q[1], fail_after=200)
    with pytest.raises(BackendError, match=r"'robot' stopped 0.200 s into .*ControlException.*reflex"):
        fb.follow(time_edge(q[1], q[2], 0.5))
    assert arm.stops == 1 and len(arm.written) == 200 and fb.faulted
    with pytest.raises(BackendError, match="fault state"):
        fb.follow(time_edge(arm.q, q[2], 0.5))
    assert len(arm.written) == 200 and arm.motions_started == 1
    fb.reset()
    assert arm.recoveries == 1 and fb.faulted is None


def test_franka_interrupt_mid_stream_stops_the_arm_and_propagates():
    q = vertex_configs()
    fb, arm = _franka(q[1], fail_after=50, fail_with=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        fb.follow(time_edge(q[1], q[2], 0.5))
    assert arm.stops == 1 and "KeyboardInterrupt" in fb.faulted and len(arm.written) == 50


def test_franka_collision_thresholds_come_from_the_planners_force_limit():
    from execution.franka_backend import collision_thresholds_for
    from planning.rollout import RolloutOptions

    limit = RolloutOptions(force_limit=100.0).force_limit  # one setting for the planner and the robot
    arm = fake_pylibfranka.FakeArm(vertex_configs()[0])
    FrankaBackend(
        "robot",
        FrankaOptions(realtime="ignore", force_limit=limit),
        module=fake_pylibfranka.make_module({"robot": arm}),
    )
    lower_tau, upper_tau, lower_f, upper_f = arm.collision_thresholds
    assert upper_f[:3] == [100.0] * 3 and lower_f[:3] == [100.0] * 3 and lower_tau == upper_tau
    # joint torque detection stays on: thresholds below the torque limits (87 Nm, 12 Nm)
    assert all(t < lim for t, lim in zip(upper_tau, [87.0] * 4 + [12.0] * 3))
    arm2 = fake_pylibfranka.FakeArm(vertex_configs()[0])
    FrankaBackend("robot", FrankaOptions(realtime="ignore"), module=fake_pylibfranka.make_module({"robot": arm2}))
    assert arm2.collision_thresholds is None  # no limit: the robot keeps its own settings
    with pytest.raises(BackendError, match="force_limit must be > 0"):
        collision_thresholds_for(0.0)


def test_sim_backend_holds_until_the_scene_is_at_rest_with_the_rollouts_criterion():
    from planning.rollout import RolloutOptions

    o, r = SimOptions(), RolloutOptions()
    assert (o.settle_linear_speed, o.settle_angular_speed, o.settle_window, o.settle_time) == (
        r.settle_linear_speed,
        r.settle_angular_speed,
        r.settle_window,
        r.settle_cap,
    )
    q = vertex_configs()
    for opts in (SimOptions(), SimOptions(settle_time=1.5)):
        # the can slides on almost no friction: it takes ~3.4 s to stop, well past the edge
        b = SimulatedBackend(make_scene(), opts, perturbation=Perturbation(friction_scale={"can": 0.01}))
        adr = b.world.object_dof_adr[2]
        b.data.qvel[adr + 1] = 0.2
        b.follow(time_edge(q[0], q[1], 0.5))
        speed = np.linalg.norm(b.data.qvel[adr : adr + 3])
        if opts.settle_time == 1.5:  # the cap ends the hold with the can still sliding
            assert not b.settled and b.settle_seconds == pytest.approx(1.5) and speed > 0.01
        else:
            assert b.settled and 2.0 < b.settle_seconds < 5.0 and speed < o.settle_linear_speed
