"""Goal resolution: pre-grasp pose at the target object by IK, collision-free; clear errors when impossible."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from casco_robot.geometry import matrix_to_quat
from casco_robot.robot import Q_HOME, default_robot
from casco_robot.scenarios import tabletop
from casco_robot.scene import Goal, Pose
from planning.collision import MujocoStaticChecker, StaticCollisionChecker
from planning.goals import GoalError, GoalOptions, pregrasp_poses, resolve_goal


@pytest.fixture(scope="module")
def scene():
    return tabletop(0, 8)


def test_object_goal_is_free_and_at_the_pregrasp_pose(scene):
    robot = default_robot()
    res = resolve_goal(scene)
    reference = MujocoStaticChecker(scene)
    candidates = pregrasp_poses(scene, scene.goal.target, scene.goal.standoff)
    obj = scene.objects[scene.object_index(scene.goal.target)]
    assert len(res.configs) >= 1
    for q, T in zip(res.configs, res.tcp_poses):
        assert reference.is_free(q)
        assert robot.within_limits(q)
        fk = robot.fk(q)
        assert np.linalg.norm(fk[:3, 3] - T[:3, 3]) < 1e-3
        assert any(np.allclose(T, c) for c in candidates)
        a = T[:3, 2]
        assert abs(a[2]) < 1e-9  # horizontal approach
        assert abs(T[2, 1]) < 1e-9  # fingers close horizontally: vertical slot
        # approaching from the robot side: the TCP is nearer the base than the object
        assert np.linalg.norm(T[:2, 3]) < np.linalg.norm(obj.pose.p[:2])
        # standoff: from the TCP along the approach, the object's nearest point is `standoff` away
        verts = obj.local_vertices() @ obj.pose.matrix()[:3, :3].T + obj.pose.p
        assert ((verts - T[:3, 3]) @ a).min() == pytest.approx(scene.goal.standoff, abs=1e-9)


def test_pose_goal_solved_by_ik(scene):
    robot = default_robot()
    q_ref = np.array([0.3, 0.2, -0.1, -1.9, 0.1, 2.2, 0.6])
    T = robot.fk(q_ref)
    g = Goal.at_pose(Pose.of(tuple(T[:3, 3]), tuple(matrix_to_quat(T[:3, :3]))))
    res = resolve_goal(dataclasses.replace(scene, goal=g))
    for q in res.configs:
        assert np.linalg.norm(robot.fk(q)[:3, 3] - T[:3, 3]) < 1e-3
        assert StaticCollisionChecker(scene).is_free(q)


def test_joint_goal_passes_through_and_colliding_joint_goal_is_refused(scene):
    res = resolve_goal(dataclasses.replace(scene, goal=Goal.joints(Q_HOME)))
    np.testing.assert_array_equal(res.configs[0], Q_HOME)
    reference = MujocoStaticChecker(scene)
    rng = np.random.default_rng(0)
    low = next(
        q for q in rng.uniform(default_robot().q_min, default_robot().q_max, (5000, 7)) if reference.static_collision(q)
    )
    with pytest.raises(GoalError, match="collides"):
        resolve_goal(dataclasses.replace(scene, goal=Goal.joints(low)))


def test_unreachable_object_gives_clear_error(scene):
    far = tabletop(0, 8)
    target = far.objects[0]
    target.pose = dataclasses.replace(target.pose, position=(1.6, 0.0, target.pose.position[2]))
    with pytest.raises(GoalError, match=target.name) as e:
        resolve_goal(far, options=GoalOptions(ik_seeds=4, yaw_offsets=(0.0, 0.35), height_offsets=(0.0,)))
    assert "no collision-free IK solution" in str(e.value)


def test_unknown_target_is_named(scene):
    with pytest.raises(GoalError, match="'no_such_object'"):
        resolve_goal(dataclasses.replace(scene, goal=Goal.at_object("no_such_object")))


def test_pregrasp_candidates_cover_yaws_heights_and_finger_axes(scene):
    opt = GoalOptions(yaw_offsets=(0.0, 0.5), height_offsets=(0.0, 0.03), finger_axes=("horizontal", "vertical"))
    poses = pregrasp_poses(scene, scene.goal.target, 0.1, opt)
    assert len(poses) == 8
    for T in poses:
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    assert all(abs(T[2, 1]) < 1e-12 for T in poses[:4]) and all(T[2, 1] == pytest.approx(1.0) for T in poses[4:])
    with pytest.raises(GoalError, match="finger axis"):
        pregrasp_poses(scene, scene.goal.target, 0.1, GoalOptions(finger_axes=("diagonal",)))
