import mujoco
import numpy as np

from casco_robot.scenarios import tabletop
from casco_robot.scene import Arrangement
from casco_robot.world import World


def test_ten_resting_objects_stay_within_1mm_for_1s_with_robot_holding():
    scene = tabletop(seed=3, n_objects=10)
    world = World(scene)
    d = world.make_data()
    x0 = world.get_arrangement(d)
    q0 = world.arm_q(d)
    for _ in range(int(1.0 / world.model.opt.timestep)):
        mujoco.mj_step(world.model, d)
    dp, _ = world.get_arrangement(d).deviation(x0)
    assert dp.max() < 1e-3, dp
    assert np.abs(world.arm_q(d) - q0).max() < 1e-3


def test_arrangement_set_and_read_back_and_maps():
    scene = tabletop(seed=1, n_objects=6)
    world = World(scene)
    d = world.make_data()
    x = scene.arrangement()
    p = x.positions.copy()
    p[2] += [0.01, -0.02, 0.0]
    x2 = Arrangement(p, x.quaternions)
    world.set_arrangement(d, x2)
    assert world.get_arrangement(d) == x2
    assert world.num_objects == 6
    # every object's geoms map back to it; robot and statics map to -1
    for i in range(6):
        assert np.any(world.geom_object == i)
    assert np.all(world.geom_object[world.geom_is_robot] == -1)
    assert world.geom_is_robot.sum() > 10 and world.geom_is_static.sum() == 1


def _lying_can_world(label: str, options=None):
    """One object of ``label`` lying on its side on the table, its axis along y (it rolls along x)."""
    from dataclasses import replace

    from casco_robot.robot import Q_HOME
    from casco_robot.scenarios import category, make_object, table_statics
    from casco_robot.scene import Goal, Pose, Scene

    cat = category(label)
    o = make_object("can", cat, 0.6, 0.0)
    o = replace(o, pose=Pose.of((0.6, 0.0, cat.size[0]), (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)))
    return World(Scene("lying", table_statics(), [o], tuple(Q_HOME.tolist()), Goal.joints(Q_HOME)), options), cat.size[
        0
    ]


def _roll(world, radius: float, v0: float, limit_s: float = 10.0):
    """Start the object rolling at ``v0`` (m/s) along +x; (stop time s or None, distance m)."""
    m = world.model
    d = world.make_data()
    dof = world.object_dof_adr[0]
    d.qvel[dof] = v0
    d.qvel[dof + 5] = -v0 / radius  # local z = world -y: rolling without slip
    for k in range(int(limit_s / m.opt.timestep)):
        mujoco.mj_step(m, d)
        if np.linalg.norm(d.qvel[dof : dof + 3]) < 1e-3 and np.linalg.norm(d.qvel[dof + 3 : dof + 6]) < 0.02:
            return (k + 1) * m.opt.timestep, float(d.qpos[world.object_qpos_adr[0]] - 0.6)
    return None, float(d.qpos[world.object_qpos_adr[0]] - 0.6)


def test_rolling_can_stops_where_coulomb_rolling_resistance_says():
    from casco_robot.world import resistance_of

    for label in ("soda can", "glass bottle"):
        world, r = _lying_can_world(label)
        b = resistance_of(label)[0]
        for v0 in (0.1, 0.3):
            t, dist = _roll(world, r, v0)
            # solid cylinder: kinetic energy (1 + 1/2) m v0^2 / 2 = rolling work b m g d / r
            d_th = v0**2 * 1.5 * r / (2 * b * 9.81)
            assert t is not None and abs(dist - d_th) < 0.1 * d_th + 0.002, (label, v0, dist, d_th)
            assert t < 2 * (2 * d_th / v0) + 0.2  # uniform deceleration stops it at t = 2 d / v0


def test_soft_pyramidal_cone_lets_the_can_roll_on():
    """The old default (pyramidal cone, impratio 1): the same can rolls more than twice as far."""
    from casco_robot.world import PhysicsOptions, resistance_of

    world, r = _lying_can_world("soda can", PhysicsOptions(cone="pyramidal", impratio=1.0))
    b = resistance_of("soda can")[0]
    _, dist = _roll(world, r, 0.3)
    assert dist > 1.4 * 0.3**2 * 1.5 * r / (2 * b * 9.81)
