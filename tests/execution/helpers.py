"""Test scene, a minimal MuJoCo rollout of the believed world and a replanner built on it.

The rollout follows the planner's rollout semantics closely enough for the executor's tests:
robot at rest at q_u, objects at rest at X, ctrl = q(t) of the shared time law at every step,
then hold q_v until the objects settle (the same settle rule as the simulated backend).
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from casco_robot.robot import Q_HOME, default_robot
from casco_robot.scene import Arrangement, Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace
from casco_robot.timing import time_edge
from casco_robot.world import World
from execution.executor import Plan
from execution.sim_backend import SimOptions
from planning.transition import mask_of

SPEED = 0.5
POS_TOL, ROT_TOL = 0.01, np.radians(10.0)
# TCP waypoints (hand pointing down, fingers spread along world x): above the start, low at
# the start, low past the block (the push), above the end.
WAYPOINTS = [(0.5, -0.2, 0.25), (0.5, -0.2, 0.025), (0.5, 0.1, 0.025), (0.5, 0.1, 0.25)]


def make_scene() -> Scene:
    table = StaticObstacle("table", [Shape.box((0.35, 0.5, 0.025))], Pose.of((0.6, 0.0, -0.025)), friction=0.8)
    block = MovableObject("block", "cardboard box", [Shape.box((0.04, 0.04, 0.035))], Pose.of((0.5, 0.0, 0.035)), mass=0.2, friction=0.6, risk_level=1)
    mug = MovableObject("mug", "mug", [Shape.cylinder(0.035, 0.05)], Pose.of((0.5, 0.30, 0.05)), mass=0.3, friction=0.6, risk_level=3)
    can = MovableObject("can", "soda can", [Shape.cylinder(0.033, 0.06)], Pose.of((0.75, -0.2, 0.06)), mass=0.35, friction=0.6, risk_level=2)
    q = vertex_configs()
    return Scene("exec-test", [table], [block, mug, can], tuple(q[0].tolist()), Goal.joints(q[-1]), workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)))


RISKS = [1.0, 5.0, 2.0]  # block, mug, can


@functools.lru_cache(maxsize=1)
def _configs() -> tuple:
    robot = default_robot()
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    out, seed = [], Q_HOME
    for p in WAYPOINTS:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        seed = robot.ik(T, seeds=[seed])
        out.append(seed)
    return tuple(map(tuple, out))


def vertex_configs() -> np.ndarray:
    return np.array(_configs())


class Rollout:
    """Simulate(X, e) in the believed world: (X', A_e, B_e) with displacement from the episode start x0."""

    def __init__(self, scene: Scene, configs: np.ndarray, x0: Arrangement, options: SimOptions | None = None):
        self.world = World(scene)
        self.data = mujoco.MjData(self.world.model)
        self.configs = configs
        self.x0 = x0
        self.options = options or SimOptions()
        self.calls = 0

    def simulate(self, x: Arrangement, u: int, v: int) -> tuple[Arrangement, int, int]:
        self.calls += 1
        w, m, d, o = self.world, self.world.model, self.data, self.options
        w.reset(d, self.configs[u], x)
        tr = time_edge(self.configs[u], self.configs[v], SPEED)
        dt = m.opt.timestep
        n = int(np.ceil(tr.duration / dt - 1e-9))
        q_cmd = tr.sample(np.minimum((np.arange(n) + 1) * dt, tr.duration))[0]
        touched = np.zeros(w.num_objects, bool)
        out = np.zeros(w.num_objects, bool)
        start = x

        def step(target):
            d.ctrl[w.arm_actuators] = target
            mujoco.mj_step(m, d)
            for c in d.contact[: d.ncon]:
                g1, g2 = c.geom1, c.geom2
                if w.geom_is_robot[g1] and w.geom_object[g2] >= 0:
                    touched[w.geom_object[g2]] = True
                if w.geom_is_robot[g2] and w.geom_object[g1] >= 0:
                    touched[w.geom_object[g1]] = True
            out[:] |= w.get_arrangement(d).displaced_mask(self.x0, POS_TOL, ROT_TOL)

        for k in range(n):
            step(q_cmd[k])
        dofs = w.object_dof_adr[:, None] + np.arange(6)
        for k in range(int(round(o.settle_time / dt))):
            step(tr.q_end)
            if k + 1 >= int(round(o.min_hold / dt)) and np.abs(d.qvel[dofs]).max() < o.settle_speed:
                break
        x1 = w.get_arrangement(d)
        moved = x1.displaced_mask(start, 1e-4, 1e-3)
        displaced = out & moved
        return x1, mask_of(np.nonzero(displaced & touched)[0]), mask_of(np.nonzero(displaced & ~touched)[0])

    def plan(self, path: list[int], x: Arrangement) -> Plan:
        predicted, direct, cascade = [], [], []
        for u, v in zip(path[:-1], path[1:]):
            x, a, b = self.simulate(x, u, v)
            predicted.append(x)
            direct.append(a)
            cascade.append(b)
        return Plan(list(path), self.configs, predicted, direct, cascade)


class RemainingPathReplanner:
    """Replans by re-predicting the rest of the original route from the observed arrangement; records its calls."""

    def __init__(self, rollout: Rollout, route: list[int]):
        self.rollout = rollout
        self.route = route
        self.calls: list[tuple[int, Arrangement, int]] = []

    def __call__(self, vertex: int, observed: Arrangement, paid: int) -> Plan | None:
        self.calls.append((vertex, observed, paid))
        if vertex not in self.route:
            return None
        return self.rollout.plan(self.route[self.route.index(vertex) :], observed)
