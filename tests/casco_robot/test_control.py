"""The control law's feed-forward is the free arm's inverse dynamics, and the free arm tracks its edge.

The edge below stays near joint 6's lower limit (q6 = 0, the limit is -0.0175 rad), where the
hand folds back towards the forearm: the roadmap's self-collision check (pinocchio, SRDF) calls
the arm free, but the convex hulls MuJoCo builds of links 5 and 7 overlap by 5-6 mm there. The
World filters robot-robot contacts; a controller model that does not saw a phantom contact of
about 250 N m on joint 6 in its inverse dynamics and drove the arm 2 rad off its path.
"""

import mujoco
import numpy as np

from casco_robot.control import ArmController
from casco_robot.robot import Q_HOME, default_robot, mujoco_robot_spec
from casco_robot.scene import Goal, Scene
from casco_robot.timing import time_edge
from casco_robot.world import World

ARMATURE, DAMPING = 0.1, 1.0  # mujoco_robot_spec's joint armature (kg m^2) and damping (N m s/rad)


def _edge_near_the_joint_6_limit() -> tuple[np.ndarray, np.ndarray]:
    qa, qb = Q_HOME.copy(), Q_HOME.copy()
    qa[[0, 5, 6]] = (-0.2, 0.0, 0.8)
    qb[[0, 5, 6]] = (0.2, 0.0, 1.2)
    return qa, qb


def _links_5_7_overlap(q: np.ndarray) -> float:
    """Deepest overlap (m) of links 5 and 7 in MuJoCo's bare robot model, with contacts as compiled."""
    m = mujoco_robot_spec().compile()
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    pair = {"panda_link5", "panda_link7"}
    dist = [c.dist for c in d.contact[: d.ncon] if {m.body(m.geom_bodyid[g]).name for g in (c.geom1, c.geom2)} == pair]
    return -min(dist, default=0.0)


def test_the_edge_overlaps_links_5_and_7_in_mujoco_but_is_free_for_the_roadmap():
    qa, qb = _edge_near_the_joint_6_limit()
    rob = default_robot()
    for s in np.linspace(0.0, 1.0, 5):
        q = qa + s * (qb - qa)
        assert not rob.self_collision(q)
        assert _links_5_7_overlap(q) > 0.004


def test_feedforward_torque_is_the_free_arm_inverse_dynamics():
    """tau = (ctrl - q_path) kp - kv qd against pinocchio's RNEA of the same URDF (gravity compensated,
    plus armature and damping): no contact force in it."""
    import pinocchio as pin

    qa, qb = _edge_near_the_joint_6_limit()
    world = World(Scene("free arm", [], [], tuple(qa), Goal.joints(qa)))
    ctl = ArmController(world.model)
    traj = time_edge(qa, qb)
    ctrl, _ = ctl.targets(traj)
    s, sd, sdd, _ = traj.path_parameter(np.arange(len(ctrl)) * ctl.dt)
    q, qd, qdd = qa + np.outer(s, traj.delta), np.outer(sd, traj.delta), np.outer(sdd, traj.delta)
    tau = (ctrl - q) * ctl.kp - ctl.kv * qd
    rob = default_robot()
    ref = np.array(
        [
            pin.rnea(rob.model, rob.data, qk, vk, ak)
            - pin.rnea(rob.model, rob.data, qk, np.zeros(7), np.zeros(7))
            + ARMATURE * ak
            + DAMPING * vk
            for qk, vk, ak in zip(q, qd, qdd)
        ]
    )
    assert np.abs(ref).max() > 1.0  # the edge asks for real torques
    assert np.abs(tau - ref).max() < 0.05, np.abs(tau - ref).max(axis=0)  # N m (17-node interpolation)


def test_free_arm_tracks_the_edge_near_the_joint_limit():
    qa, qb = _edge_near_the_joint_6_limit()
    world = World(Scene("free arm", [], [], tuple(qa), Goal.joints(qa)))
    errors = {}
    for feedforward in (True, False):
        d = world.make_data()
        ctrl, q_ref = ArmController(world.model, feedforward).targets(time_edge(qa, qb))
        err = 0.0
        for k in range(len(ctrl)):
            d.ctrl[world.arm_actuators] = ctrl[k]
            mujoco.mj_step(world.model, d)
            assert d.ncon == 0  # nothing to touch: the world filters the arm's own links
            err = max(err, float(np.abs(world.arm_q(d) - q_ref[k]).max()))
        errors[feedforward] = err
    # with the feed-forward the free arm tracks far better than without (it misses by 2 rad with phantom contacts)
    assert errors[True] < 0.002, errors
    assert errors[True] < errors[False] / 3, errors
