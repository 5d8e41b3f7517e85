"""The reality gap's true worlds (``casco-robot bench gap``, step 3 of :mod:`experiments.reality_gap`).

World k of an instance is the generator's scene under a :class:`~casco_robot.model_error.ModelError`
drawn from ``numpy.random.default_rng((instance, k))`` (the documented distribution, in
``casco_robot.model_error``, which the risk-bounded planner's hypotheses draw from too), redrawn until
it rests. :class:`GroundTruthBackend` is the executor's robot in that world: it records which true
objects left the displacement tolerance of their start after every trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from casco_robot.errors import CascoError
from casco_robot.model_error import REST_SECONDS, REST_TOLERANCE_M, ModelError, draw_error, perturbed_scene
from casco_robot.model_error import rest_motion as _world_rest_motion
from casco_robot.scene import Arrangement, Scene
from execution.sim_backend import Perturbation, SimulatedBackend

DISPLACED_POSITION = 0.01  # m, the planner's displacement tolerance
DISPLACED_ROTATION = math.radians(10.0)


@dataclass
class TrueWorld:
    """One drawn true world: the scene (masses, frictions, poses changed), the factors per object and
    how many draws were rejected for not resting."""

    scene: Scene
    mass: np.ndarray
    friction: np.ndarray
    rolling: np.ndarray
    shift: np.ndarray  # (n, 2) m
    yaw: np.ndarray  # (n,) rad
    redraws: int = 0
    rest_motion_m: float = 0.0
    error: ModelError = field(default_factory=ModelError)

    def backend(self, observer: Any = None) -> SimulatedBackend:
        """A fresh simulated backend of this world (the executor's robot)."""
        scene = self.scene
        if self.error.is_zero:
            return SimulatedBackend(scene, observer=observer)
        # scene already holds the scaled masses and frictions; the explicit unit scales only make each
        # object's own friction rule its contacts (geom priority), as a friction-perturbed backend does
        ones = {o.name: 1.0 for o in scene.objects}
        backend = SimulatedBackend(scene, perturbation=Perturbation(friction_scale=ones), observer=observer)
        model, world = backend.world.model, backend.world
        for i in range(len(scene.objects)):
            geoms = world.geom_object == i
            model.geom_friction[geoms, 1] *= self.friction[i]  # torsional: mu * a * 2/3
            model.geom_friction[geoms, 2] *= self.rolling[i]
        return backend


def rest_motion(backend: SimulatedBackend, seconds: float = REST_SECONDS) -> float:
    """Largest object displacement (m) of the backend's world over ``seconds`` with the arm holding its start."""
    world = backend.world
    return _world_rest_motion(world, world.make_data(), seconds)


def draw_world(scene: Scene, error: ModelError, instance: int, world: int) -> TrueWorld:
    """True world ``world`` of ``instance``: ``scene`` under ``error``, redrawn until it rests."""
    n = len(scene.objects)
    if error.is_zero:
        z = np.zeros(n)
        return TrueWorld(scene, z + 1, z + 1, z + 1, np.zeros((n, 2)), z, 0, 0.0, error)
    rng = np.random.default_rng((int(instance), int(world)))
    motion = math.inf
    for attempt in range(error.max_redraws + 1):
        d = draw_error(rng, error, n)
        tw = TrueWorld(perturbed_scene(scene, d), d.mass, d.friction, d.rolling, d.shift, d.yaw, attempt)
        tw.error = error
        motion = rest_motion(tw.backend())
        tw.rest_motion_m = motion
        if motion <= REST_TOLERANCE_M:
            return tw
    raise CascoError(
        f"{scene.name}: no true world of instance {instance}, world {world} rests within "
        f"{error.max_redraws + 1} draws (last moved {motion * 1e3:.1f} mm in {REST_SECONDS:g} s)"
    )


class GroundTruthBackend:
    """The executor's backend: a simulated backend of the true world whose objects are checked against
    their start after every trajectory (``displaced``, true object indices)."""

    def __init__(self, backend: SimulatedBackend):
        self.inner = backend
        self.start = backend.world.get_arrangement(backend.data)
        self.displaced = 0
        self.trajectories = 0

    def _check(self) -> None:
        self.trajectories += 1
        x = self.inner.world.get_arrangement(self.inner.data)
        out = x.displaced_mask(self.start, DISPLACED_POSITION, DISPLACED_ROTATION)
        self.displaced |= sum(1 << int(i) for i in np.flatnonzero(out))

    def follow(self, trajectory: Any) -> None:
        try:
            self.inner.follow(trajectory)
        finally:
            self._check()

    def read_joints(self) -> np.ndarray:
        return self.inner.read_joints()

    def stop(self) -> None:
        self.inner.stop()

    def recover(self) -> None:
        self.inner.recover()
        self._check()

    def observe_arrangement(self) -> Arrangement | None:
        return self.inner.observe_arrangement()

    def move_to(self, q: np.ndarray, speed_factor: float = 0.2) -> None:
        from execution.backend import move_to

        move_to(self, q, speed_factor)
