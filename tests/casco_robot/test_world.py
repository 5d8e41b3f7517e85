import mujoco
import numpy as np

from casco_robot.scene import Arrangement
from casco_robot.world import World
from experiments.scenarios import tabletop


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
