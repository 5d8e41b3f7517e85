import mujoco
import numpy as np
import pytest

from casco_robot.errors import IKError
from casco_robot.geometry import matrix_to_quat, quat_angle
from casco_robot.robot import Q_HOME, Q_MAX, Q_MIN, default_robot, mujoco_robot_spec


@pytest.fixture(scope="module")
def robot():
    return default_robot()


def test_pinocchio_and_mujoco_agree_on_tcp_at_100_configurations(robot):
    m = mujoco_robot_spec().compile()
    d = mujoco.MjData(m)
    sid = m.site("tcp").id
    rng = np.random.default_rng(1)
    worst_p = worst_r = 0.0
    for _ in range(100):
        q = rng.uniform(Q_MIN, Q_MAX)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        T = robot.fk(q)
        worst_p = max(worst_p, float(np.linalg.norm(d.site_xpos[sid] - T[:3, 3])))
        q_mj = matrix_to_quat(d.site_xmat[sid].reshape(3, 3))
        worst_r = max(worst_r, float(quat_angle(q_mj, matrix_to_quat(T[:3, :3]))))
    assert worst_p < 1e-4
    assert worst_r < 1e-4


def test_jacobian_matches_finite_differences(robot):
    q = Q_HOME + 0.1
    J = robot.jacobian(q)
    eps = 1e-6
    for k in range(7):
        dq = np.zeros(7)
        dq[k] = eps
        dp = (robot.fk(q + dq)[:3, 3] - robot.fk(q - dq)[:3, 3]) / (2 * eps)
        assert np.allclose(J[:3, k], dp, atol=1e-6)


def test_ik_reaches_reachable_poses_within_1mm_and_0p01rad(robot):
    rng = np.random.default_rng(7)
    reached = 0
    for _ in range(10):
        q_true = rng.uniform(Q_MIN + 0.2, Q_MAX - 0.2)
        if robot.self_collision(q_true):
            continue
        target = robot.fk(q_true)
        q = robot.ik(target)
        T = robot.fk(q)
        assert np.linalg.norm(T[:3, 3] - target[:3, 3]) < 1e-3
        assert quat_angle(matrix_to_quat(T[:3, :3]), matrix_to_quat(target[:3, :3])) < 0.01
        assert robot.within_limits(q)
        reached += 1
    assert reached >= 5


def test_ik_unreachable_pose_raises_clear_error(robot):
    target = robot.fk(Q_HOME)
    target[:3, 3] = [1.6, 0.0, 0.4]  # beyond the Panda's ~0.855 m reach
    with pytest.raises(IKError, match="no IK solution"):
        robot.ik(target)


def test_self_collision_detects_folded_arm(robot):
    assert not robot.self_collision(Q_HOME)
    folded = Q_HOME.copy()
    folded[3] = -3.0
    folded[5] = 0.0  # hand folded back into the upper arm
    folded[1] = 1.7
    assert robot.self_collision(folded)
