"""The documented model-error distribution: how a world may differ from the scene the planner holds.

One distribution serves two users: the reality-gap benchmark draws its *true worlds* from it
(``experiments.gap_worlds``, seeded by (instance, world)), and the risk-bounded planner draws its
*physics hypotheses* from it (``planning.hypotheses``, seeded on a stream of its own), so the planner
hedges against exactly the error the evaluation applies.

A draw, per object in scene order: a mass factor, a sliding friction factor and a rolling resistance
factor, each log-uniform in ``ModelError.mass`` / ``friction`` / ``rolling`` (default [1/1.5, 1.5]),
then a planar offset (two normal draws, std ``position_std`` = 3 mm) and a yaw (normal, std
``yaw_std`` = 0.03 rad). The scaled objects' own friction rules their contacts (geom priority 1:
MuJoCo otherwise takes the larger friction of two touching geoms); the torsional resistance
(mu * a * 2/3 in the world builder) follows the friction factor, the rolling one its own factor
(:func:`scale_resistance`). A world is accepted when it rests (:func:`rest_motion`: 1 s with the arm
holding, no object moves more than 5 mm; a nudge that makes objects interpenetrate fails it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from casco_robot.geometry import quat_multiply, yaw_quat
from casco_robot.scene import Pose, Scene

REST_SECONDS = 1.0  # the instance table's rest check (experiments.instances)
REST_TOLERANCE_M = 0.005


@dataclass
class ModelError:
    """How a world differs from the scene (module docstring). Ranges are (low, high) of log-uniform
    factors; ``(1, 1)`` leaves the value as it is. Standard deviations in m and rad. (A table of the
    configuration file: ``[planner.hypotheses.error]``.)"""

    mass: tuple[float, float] = (1 / 1.5, 1.5)
    friction: tuple[float, float] = (1 / 1.5, 1.5)
    rolling: tuple[float, float] = (1 / 1.5, 1.5)
    position_std: float = 0.003
    yaw_std: float = 0.03
    max_redraws: int = 20

    @classmethod
    def zero(cls) -> ModelError:
        """No error: the world is the scene itself, physics and all."""
        return cls((1.0, 1.0), (1.0, 1.0), (1.0, 1.0), 0.0, 0.0)

    @property
    def is_zero(self) -> bool:
        return (
            all(r == (1.0, 1.0) for r in (self.mass, self.friction, self.rolling))
            and self.position_std == 0
            and self.yaw_std == 0
        )

    @property
    def name(self) -> str:
        """The error's part of a record's configuration name."""
        return f"m{self.mass[1]:g}-f{self.friction[1]:g}-r{self.rolling[1]:g}-p{self.position_std * 1e3:g}mm-y{self.yaw_std:g}"

    def validate(self) -> None:
        """ConfigError naming the field that is out of range."""
        from casco_robot.errors import ConfigError

        for what in ("mass", "friction", "rolling"):
            lo, hi = getattr(self, what)
            if not (0.0 < lo <= hi < math.inf):
                raise ConfigError(f"{what} must be (low, high) with 0 < low <= high, got {(lo, hi)}")
        for what in ("position_std", "yaw_std"):
            v = getattr(self, what)
            if not 0.0 <= v < math.inf:
                raise ConfigError(f"{what} must be a finite number >= 0, got {v!r}")
        if self.max_redraws < 0:
            raise ConfigError(f"max_redraws must be >= 0, got {self.max_redraws}")


@dataclass
class ErrorDraw:
    """One draw of the error for a scene of n objects: the factors and the pose nudges."""

    mass: np.ndarray
    friction: np.ndarray
    rolling: np.ndarray
    shift: np.ndarray  # (n, 2) m
    yaw: np.ndarray  # (n,) rad


def log_uniform(rng: np.random.Generator, bounds: tuple[float, float], n: int) -> np.ndarray:
    """n factors log-uniform in ``bounds`` (the constant ``bounds[0]`` when the range is empty)."""
    lo, hi = bounds
    return np.exp(rng.uniform(math.log(lo), math.log(hi), n)) if hi > lo else np.full(n, float(lo))


def draw_error(rng: np.random.Generator, error: ModelError, n: int) -> ErrorDraw:
    """The next draw of ``rng``: masses, frictions, rolling resistances (n each), shifts (n, 2), yaws (n)."""
    mass = log_uniform(rng, error.mass, n)
    friction = log_uniform(rng, error.friction, n)
    rolling = log_uniform(rng, error.rolling, n)
    shift = rng.normal(0.0, 1.0, (n, 2)) * error.position_std
    yaw = rng.normal(0.0, 1.0, n) * error.yaw_std
    return ErrorDraw(mass, friction, rolling, shift, yaw)


def perturbed_scene(scene: Scene, draw: ErrorDraw) -> Scene:
    """``scene`` with every object's mass and friction scaled and its pose nudged by ``draw``."""
    objects = []
    shift, yaw = draw.shift, draw.yaw
    for i, o in enumerate(scene.objects):
        pos = np.asarray(o.pose.position, dtype=float) + np.array([shift[i, 0], shift[i, 1], 0.0])
        quat = quat_multiply(yaw_quat(float(yaw[i])), np.asarray(o.pose.quaternion, dtype=float))
        pose = Pose.of(pos, quat) if (shift[i].any() or yaw[i]) else o.pose
        objects.append(
            replace(o, mass=float(o.mass * draw.mass[i]), friction=float(o.friction * draw.friction[i]), pose=pose)
        )
    return replace(scene, objects=objects)


def scale_resistance(model: Any, geom_object: np.ndarray, friction: np.ndarray, rolling: np.ndarray) -> None:
    """In a compiled MuJoCo ``model`` of a perturbed scene (its objects' sliding friction already
    scaled): each object's own friction rules its contacts (geom priority 1), its torsional
    resistance follows its friction factor, its rolling resistance its rolling factor."""
    objects = geom_object >= 0
    model.geom_priority[objects] = 1
    for i in range(len(friction)):
        geoms = geom_object == i
        model.geom_friction[geoms, 1] *= friction[i]  # torsional: mu * a * 2/3
        model.geom_friction[geoms, 2] *= rolling[i]


def rest_motion(world: Any, data: Any, seconds: float = REST_SECONDS) -> float:
    """Largest object displacement (m) of ``world`` over ``seconds`` from ``data`` (the arm holding)."""
    import mujoco

    x0 = world.object_positions(data).copy()
    for _ in range(int(round(seconds / world.model.opt.timestep))):
        mujoco.mj_step(world.model, data)
    moved = np.linalg.norm(world.object_positions(data) - x0, axis=1)
    return float(moved.max(initial=0.0))
