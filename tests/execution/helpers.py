"""Test scene, a minimal MuJoCo rollout of the believed world and a replanner built on it.

The prediction is the planner's MujocoTransitionModel of the believed world.
"""

from __future__ import annotations

import functools

import numpy as np

from casco_robot.robot import Q_HOME, default_robot
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement, Goal, MovableObject, Pose, Scene, Shape, StaticObstacle, Workspace
from execution.executor import Plan
from execution.sim_backend import SimOptions
from planning.rollout import MujocoTransitionModel, RolloutOptions

SPEED = 0.5
POS_TOL, ROT_TOL = 0.01, np.radians(10.0)
# TCP waypoints (hand pointing down, fingers spread along world x): above the start, low at
# the start, low past the block (the push), above the end.
WAYPOINTS = [(0.5, -0.2, 0.25), (0.5, -0.2, 0.025), (0.5, 0.1, 0.025), (0.5, 0.1, 0.25)]


def make_scene() -> Scene:
    table = StaticObstacle("table", [Shape.box((0.35, 0.5, 0.025))], Pose.of((0.6, 0.0, -0.025)), friction=0.8)
    block = MovableObject(
        "block",
        "cardboard box",
        [Shape.box((0.04, 0.04, 0.035))],
        Pose.of((0.5, 0.0, 0.035)),
        mass=0.2,
        friction=0.6,
        risk_level=1,
    )
    mug = MovableObject(
        "mug", "mug", [Shape.cylinder(0.035, 0.05)], Pose.of((0.5, 0.30, 0.05)), mass=0.3, friction=0.6, risk_level=3
    )
    can = MovableObject(
        "can",
        "soda can",
        [Shape.cylinder(0.033, 0.06)],
        Pose.of((0.75, -0.2, 0.06)),
        mass=0.35,
        friction=0.6,
        risk_level=2,
    )
    q = vertex_configs()
    return Scene(
        "exec-test",
        [table],
        [block, mug, can],
        tuple(q[0].tolist()),
        Goal.joints(q[-1]),
        workspace=Workspace((-0.2, -0.8, -0.05), (1.2, 0.8, 1.5)),
    )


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
    """Simulate(X, e) in the believed world with the planner's own transition model (same control law
    as the simulated backend), so an unperturbed execution must match the prediction."""

    def __init__(self, scene: Scene, configs: np.ndarray, x0: Arrangement, options: SimOptions | None = None):
        self.model = MujocoTransitionModel(
            scene,
            configs,
            RolloutOptions(robot=RobotSettings(speed_factor=SPEED), shortcut=False),
            start_arrangement=x0,
        )
        self.configs = configs
        self.x0 = x0
        self.calls = 0

    def simulate(self, x: Arrangement, u: int, v: int) -> tuple[Arrangement, int, int]:
        self.calls += 1
        t = self.model.simulate(x, (u, v))
        assert t.ok, t.failure
        return t.arrangement, t.direct, t.cascade

    def plan(self, path: list[int], x: Arrangement) -> Plan:
        predicted, direct, cascade = [], [], []
        for u, v in zip(path[:-1], path[1:]):
            x, a, b = self.simulate(x, u, v)
            predicted.append(x)
            direct.append(a)
            cascade.append(b)
        return Plan(list(path), self.configs, predicted, direct, cascade)


class RemainingPathReplanner:
    """Replans by re-predicting the rest of the original route from the observed arrangement; records its
    calls (vertex, observed, paid) and the keyword arguments of each (``absent``, ``blocked``) in
    ``extras``. A route whose next edge is blocked has no alternative here: None. Absent objects stay
    in the prediction (this stand-in's believed world is fixed; execution.replanning leaves them out)."""

    def __init__(self, rollout: Rollout, route: list[int]):
        self.rollout = rollout
        self.route = route
        self.calls: list[tuple[int, Arrangement, int]] = []
        self.extras: list[dict] = []

    def __call__(self, vertex: int, observed: Arrangement, paid: int, **extra) -> Plan | None:
        self.calls.append((vertex, observed, paid))
        self.extras.append(extra)
        if vertex not in self.route:
            return None
        rest = self.route[self.route.index(vertex) :]
        if tuple(rest[:2]) in {tuple(e) for e in extra.get("blocked", ())}:
            return None
        return self.rollout.plan(self.route[self.route.index(vertex) :], observed)
