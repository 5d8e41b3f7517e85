"""The Franka's hand-force estimate from contacts (experiments/bench_wrench.py): the mapping, the
contact forces it reads from MuJoCo, and a smoke run of the bench."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from casco_robot.instances import benchmark_instance
from casco_robot.robot import FLANGE_FRAME, TCP_FRAME, Robot, mujoco_robot_spec
from experiments.bench_wrench import contact_wrench, hand_wrench, jacobian_k, main, plan_path, replay_wrench
from planning.rollout import MujocoTransitionModel, RolloutError

Q = np.array([0.3, -0.4, 0.2, -2.1, 0.1, 1.9, 0.6])


@pytest.fixture(scope="module")
def arm():
    """The bare MuJoCo Panda (base at the origin) at Q, kinematics done."""
    m = mujoco_robot_spec().compile()
    d = mujoco.MjData(m)
    d.qpos[:7] = Q
    mujoco.mj_forward(m, d)
    return m, d


def _point_jacobian(m, d, point, body):
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jp, jr, point, m.body(body).id)
    return jp[:, :7]


def test_a_force_on_the_hand_reads_as_itself_at_the_tcp_and_the_flange(arm):
    m, d = arm
    point = d.xpos[m.body("panda_hand").id] + np.array([0.02, -0.03, 0.05])  # off the K frame's origin
    force = np.array([30.0, -12.0, 45.0])
    tau = _point_jacobian(m, d, point, "panda_hand").T @ force
    at_tcp = hand_wrench(jacobian_k(mujoco, m, d, m.site("tcp").id), tau)
    np.testing.assert_allclose(at_tcp[:3], force, rtol=0.01)
    flange = m.body(FLANGE_FRAME).id
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacBody(m, d, jp, jr, flange)
    at_flange = hand_wrench(np.vstack([jp[:, :7], jr[:, :7]]), tau)
    np.testing.assert_allclose(at_flange[:3], at_tcp[:3], rtol=1e-9, atol=1e-9)  # the force part: any K on the hand
    # the moments differ by the lever between the two origins
    r = d.site_xpos[m.site("tcp").id] - d.xpos[flange]
    np.testing.assert_allclose(at_flange[3:], at_tcp[3:] + np.cross(r, at_tcp[:3]), atol=1e-6)


def test_a_force_on_link4_maps_through_the_pseudo_inverse_as_pinocchio_computes_it(arm):
    """A contact at link 4's origin (joint 4's axis): only joints 1-4 feel it, and the hand estimate is
    (J_K J_K^T)^-1 J_K J_p^T F with both Jacobians from pinocchio (an independent model)."""
    m, d = arm
    force = np.array([0.0, 40.0, -10.0])
    point = d.xpos[m.body("panda_link4").id]
    tau = _point_jacobian(m, d, point, "panda_link4").T @ force
    np.testing.assert_allclose(tau[4:], 0.0, atol=1e-9)
    est = hand_wrench(jacobian_k(mujoco, m, d, m.site("tcp").id), tau)
    robot = Robot()
    jk = robot.jacobian(Q, TCP_FRAME)
    jp = robot.jacobian(Q, "panda_link4")[:3]
    expected = np.linalg.solve(jk @ jk.T, jk @ (jp.T @ force))
    np.testing.assert_allclose(tau, jp.T @ force, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(est, expected, rtol=1e-6, atol=1e-6)
    assert abs(np.linalg.norm(est[:3]) / np.linalg.norm(force) - 1.0) > 0.05  # a link contact does not read as itself


def test_contact_torques_match_mujocos_constraint_forces_and_sensors():
    """An object pressed into the hand: the contacts' J^T f over the arm equals MuJoCo's own constraint
    torques on the arm's joints (signs and frames right), and the per-object net force equals the
    transition model's contact sensor (the planner's number)."""
    scene = benchmark_instance("tabletop", 0)
    model = MujocoTransitionModel(scene, np.array([scene.q_start]))
    try:
        m, d, w = model.model, model.data, model.world
        mujoco.mj_resetData(m, d)
        d.qpos[:7] = scene.q_start
        x = scene.arrangement()
        d.qpos[7 : 7 + 7 * w.num_objects] = np.hstack([x.positions, x.quaternions]).ravel()
        mujoco.mj_kinematics(m, d)
        d.qpos[7:10] = d.site_xpos[w.tcp_site] + np.array([0.0, 0.0, 0.05])  # object 0 into the hand
        mujoco.mj_forward(m, d)
        cw = contact_wrench(mujoco, m, d, w.geom_is_robot, w.geom_object, w.tcp_site)
        assert cw is not None and cw.planner_force > 1.0
        robot_static = [
            i
            for i in range(d.ncon)
            if w.geom_is_robot[d.contact[i].geom[0]] != w.geom_is_robot[d.contact[i].geom[1]]
            and (w.geom_object[d.contact[i].geom[0]] < 0 and w.geom_object[d.contact[i].geom[1]] < 0)
        ]
        assert not robot_static  # only robot-object contacts act on the arm
        np.testing.assert_allclose(cw.tau, d.qfrc_constraint[:7], rtol=1e-6, atol=1e-6)
        sensed = d.sensordata.reshape(w.num_objects, 5)[:, 2:5]
        np.testing.assert_allclose(np.linalg.norm(cw.object_forces, axis=1), np.linalg.norm(sensed, axis=1), atol=1e-6)
    finally:
        model.close()


def test_smoke_run(tmp_path, capsys):
    summary = main(["--smoke", "--cache-dir", str(tmp_path / "cache"), "--markdown", str(tmp_path / "w.md")])
    assert summary["edges"] >= 1
    assert 0.9 < summary["ratio_at_peak"]["median"] < 1.1  # hand contacts read as themselves
    text = (tmp_path / "w.md").read_text()
    assert "ratio of peaks" in text and "panda_link4" in text
    assert "tabletop 0:" in capsys.readouterr().out


def test_the_hand_force_measure_is_the_net_force_and_the_default_is_unchanged(tmp_path):
    """RolloutOptions.force_measure = "hand": a rollout's peak is the net force of every object on the
    robot (the contacts' sum per step); the default stays the largest per-object force."""
    # tabletop 2 on 8 routes: a plan that pushes two objects at once (tabletop 0's on 4 routes did, by pushing
    # its target, which a plan may no longer do: target_displaced)
    scene, configs, path, rollout = plan_path("tabletop", 2, str(tmp_path / "cache"), 30.0, 200, 8)
    by_object = replay_wrench(scene, configs, path, rollout)
    hand = replay_wrench(scene, configs, path, replace(rollout, force_measure="hand"))
    assert any(e.peak_net > 1.01 * e.peak_true for e in by_object)  # this plan pushes two objects at once
    for a, b in zip(by_object, hand, strict=True):
        assert a.peak_force == pytest.approx(a.peak_true, rel=1e-9, abs=1e-9)
        assert b.peak_force == pytest.approx(a.peak_net, rel=1e-9, abs=1e-9)
    with pytest.raises(RolloutError, match="force_measure"):
        replace(rollout, force_measure="links").validate()
