"""Simulated robot backend: a MuJoCo world built from the *true* scene, standing in for reality.

The true scene may differ from the planner's belief (:class:`Perturbation`: per-object mass and
friction scales, seeded random scales, pose noise), so execution can meet the surprises the
discrepancy-triggered replanning is for. The physics steps with the arm's position actuators
tracking the trajectory q(t) at every step, then holds the last configuration until the objects
settle, faster than real time by default. Faults can be injected on request; after a fault the
backend refuses motion until :meth:`SimulatedBackend.recover` (the arm stays where the fault left
it, as after libfranka's automatic error recovery) or :meth:`SimulatedBackend.reset`, like a robot
in reflex mode.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from casco_robot.control import ArmController
from casco_robot.errors import ConfigError
from casco_robot.geometry import quat_multiply, yaw_quat
from casco_robot.scene import Arrangement, Pose, Scene
from casco_robot.timing import EdgeTrajectory
from casco_robot.world import PhysicsOptions, World
from execution.backend import BackendError, TrajectoryCheck, move_to, validate_trajectory

Observer = Callable[[World, object], "Arrangement | None"]  # (world, MjData) -> observed arrangement


@dataclass
class Perturbation:
    """How the true scene differs from the planner's belief. All scales multiply the believed value.

    ``mass_scale`` / ``friction_scale``: per object name. ``random_mass_scale`` /
    ``random_friction_scale``: (low, high) range of a log-uniform scale drawn with ``seed`` for
    every object not named explicitly (None = unchanged). ``position_noise``: std (m) of a planar
    x/y offset of every object; ``yaw_noise``: std (rad) of a rotation about the vertical.
    """

    mass_scale: dict[str, float] = field(default_factory=dict)
    friction_scale: dict[str, float] = field(default_factory=dict)
    random_mass_scale: tuple[float, float] | None = None
    random_friction_scale: tuple[float, float] | None = None
    position_noise: float = 0.0
    yaw_noise: float = 0.0
    seed: int = 0


def perturb_scene(scene: Scene, perturbation: Perturbation) -> Scene:
    """The true scene: ``scene`` with masses, frictions and object poses perturbed as ``perturbation`` says."""
    p = perturbation
    names = set(scene.object_names)
    for what, table in (("mass_scale", p.mass_scale), ("friction_scale", p.friction_scale)):
        for name, s in table.items():
            if name not in names:
                raise ConfigError(
                    f"perturbation {what} names unknown object {name!r}; objects are {list(scene.object_names)}"
                )
            if not s > 0.0:
                raise ConfigError(f"perturbation {what}[{name!r}] must be > 0, got {s}")
    for what, rng_ in (("random_mass_scale", p.random_mass_scale), ("random_friction_scale", p.random_friction_scale)):
        if rng_ is not None and not (0.0 < rng_[0] <= rng_[1]):
            raise ConfigError(f"perturbation {what} must be (low, high) with 0 < low <= high, got {rng_}")
    if p.position_noise < 0 or p.yaw_noise < 0:
        raise ConfigError(f"perturbation noise must be >= 0, got position {p.position_noise}, yaw {p.yaw_noise}")
    rng = np.random.default_rng(p.seed)
    objects = []
    for o in scene.objects:
        # Always draw, so that one object's explicit scale does not shift the others' random draws.
        rm = float(np.exp(rng.uniform(*np.log(p.random_mass_scale)))) if p.random_mass_scale else 1.0
        rf = float(np.exp(rng.uniform(*np.log(p.random_friction_scale)))) if p.random_friction_scale else 1.0
        dxy = rng.normal(0.0, 1.0, 2) * p.position_noise
        dyaw = float(rng.normal(0.0, 1.0)) * p.yaw_noise
        mass = o.mass * p.mass_scale.get(o.name, rm)
        friction = o.friction * p.friction_scale.get(o.name, rf)
        pose = o.pose
        if p.position_noise > 0 or p.yaw_noise > 0:
            pos = np.asarray(o.pose.position) + np.array([dxy[0], dxy[1], 0.0])
            quat = quat_multiply(yaw_quat(dyaw), np.asarray(o.pose.quaternion))
            pose = Pose.of(pos, quat)
        objects.append(replace(o, mass=mass, friction=friction, pose=pose))
    return replace(scene, objects=objects)


@dataclass
class SimOptions:
    """Settings of the simulated backend.

    ``realtime``: pace the physics to the wall clock (False: as fast as it computes).
    At the end of a trajectory the arm holds q_v until the scene is at rest, with the planner's
    rollout criterion (planning.rollout.RolloutOptions: every object below ``settle_linear_speed``
    m/s and ``settle_angular_speed`` rad/s for ``settle_window`` s), so an observation never
    catches an object still rolling; ``settle_time`` is the cap (s), a safety net as in the rollout.
    ``min_hold``: shortest hold (s).
    ``tracking_error_limit``: joint error (rad) between command and state beyond which the arm
    faults, as the Franka's reflexes would.
    ``fail_on_edge``: 0-based index of the accepted trajectory during which a fault is injected,
    ``fail_at_fraction`` of the way through it. ``fail_after_s``: inject a fault once this much
    trajectory time (s, summed over trajectories since reset) has been executed.
    ``check``: the pre-motion trajectory check (None = Panda full limits at 1 kHz).
    """

    physics: PhysicsOptions | None = None
    realtime: bool = False
    settle_time: float = 20.0
    min_hold: float = 0.2
    settle_linear_speed: float = 0.002
    settle_angular_speed: float = 0.05
    settle_window: float = 0.1
    tracking_error_limit: float = 0.2
    fail_on_edge: int | None = None
    fail_at_fraction: float = 0.5
    fail_after_s: float | None = None
    check: TrajectoryCheck | None = None


class SimulatedBackend:
    """A MuJoCo world of the true scene driven like the real arm (see the module docstring).

    The true scene is ``scene`` (the planner's belief) changed by ``perturbation`` (None: the
    belief itself, so an unperturbed backend behaves exactly like the planner's simulator).

    ``observer(world, data)`` replaces the ground-truth observation (a simulated camera plus
    perception, later). Counters for tests and reports: ``follow_calls`` (every follow request,
    refused ones included), ``executed`` (trajectories accepted and run), ``stop_calls``,
    ``faulted`` (the fault message or None), ``recoveries`` (faults cleared by recover()),
    ``motion_time`` (s of trajectory executed).
    """

    def __init__(
        self,
        scene: Scene,
        options: SimOptions | None = None,
        perturbation: Perturbation | None = None,
        observer: Observer | None = None,
    ) -> None:
        import mujoco

        self._mujoco = mujoco
        self.options = options or SimOptions()
        if not 0.0 <= self.options.fail_at_fraction <= 1.0:
            raise ConfigError(f"fail_at_fraction must lie in [0, 1], got {self.options.fail_at_fraction}")
        self.perturbation = perturbation
        self.scene = scene if perturbation is None else perturb_scene(scene, perturbation)
        self.world = World(self.scene, self.options.physics)
        if perturbation is not None:
            rescaled = (
                set(perturbation.friction_scale)
                if perturbation.random_friction_scale is None
                else set(scene.object_names)
            )
            self._own_contact_friction(rescaled)
        self.observer = observer
        self.data = mujoco.MjData(self.world.model)
        self._controller = ArmController(self.world.model)
        self.reset()

    def _own_contact_friction(self, names: set[str]) -> None:
        # MuJoCo takes the larger friction of two touching geoms, so a slippery object on a grippy
        # table would still grip. A higher geom priority makes a rescaled object's own friction
        # rule its contacts; objects left alone keep the planner's contact model exactly.
        idx = [self.scene.object_index(n) for n in names]
        self.world.model.geom_priority[np.isin(self.world.geom_object, idx)] = 1

    # ------------------------------------------------------------------ state

    def reset(self, q: np.ndarray | None = None, arrangement: Arrangement | None = None) -> None:
        """Robot at rest at ``q`` (default: the scene's start), objects at ``arrangement`` (default: the scene's); clears a fault."""
        q0 = np.asarray(self.scene.q_start if q is None else q, dtype=float)
        self.world.reset(self.data, q0, arrangement or self.scene.arrangement())
        self.faulted: str | None = None
        self.recoveries = 0
        self.follow_calls = 0
        self.executed = 0
        self.stop_calls = 0
        self.motion_time = 0.0
        self.settled, self.settle_seconds = True, 0.0

    @property
    def time(self) -> float:
        """Simulated time since reset (s)."""
        return float(self.data.time)

    def read_joints(self) -> np.ndarray:
        return self.world.arm_q(self.data)

    def observe_arrangement(self) -> Arrangement | None:
        if self.observer is not None:
            return self.observer(self.world, self.data)
        return self.world.get_arrangement(self.data)

    def move_to(self, q: np.ndarray, speed_factor: float = 0.2) -> None:
        move_to(self, q, speed_factor)

    def recover(self) -> None:
        """Clear a fault where the arm is (libfranka's automatic error recovery; the world is not reset):
        the arm holds its measured joints until it and the objects are at rest, then accepts motion."""
        if self.faulted is None:
            return
        self.faulted = None
        self.recoveries += 1
        self._hold(self.read_joints(), time.perf_counter(), self.data.time)

    def stop(self) -> None:
        """Hold the current joint positions (the arm is at rest after every follow, so this only pins it)."""
        self.stop_calls += 1
        self.data.ctrl[self.world.arm_actuators] = self.world.arm_q(self.data)

    # ------------------------------------------------------------------ motion

    def follow(self, trajectory: EdgeTrajectory) -> None:
        """Validate ``trajectory`` (TrajectoryError, nothing moves), run it, hold until objects settle.

        Raises BackendError on an injected fault or a tracking error; the arm then holds where
        it is and every further follow is refused until :meth:`reset`.
        """
        self.follow_calls += 1
        if self.faulted is not None:
            raise BackendError(
                f"simulated robot is in fault state ({self.faulted}); call reset() before commanding motion"
            )
        validate_trajectory(trajectory, self.read_joints(), self.options.check)
        index = self.executed
        self.executed += 1
        m, d, w = self.world.model, self.data, self.world
        mujoco = self._mujoco
        dt = m.opt.timestep
        n = int(np.ceil(trajectory.duration / dt - 1e-9))
        fault_step = self._fault_step(index, trajectory.duration, dt, n)
        # The planner's control law (casco_robot.control): what was predicted is what runs.
        ctrl, q_cmd = self._controller.targets(trajectory)
        wall0, sim0 = time.perf_counter(), d.time
        limit = self.options.tracking_error_limit
        for k in range(n):
            if k == fault_step:
                self._fault(f"injected fault {k * dt:.3f} s into trajectory #{index}")
            d.ctrl[w.arm_actuators] = ctrl[k]
            mujoco.mj_step(m, d)
            err = np.abs(d.qpos[w.arm_qpos_adr] - q_cmd[k]).max()
            if err > limit:
                self._fault(
                    f"tracking error {err:.3f} rad exceeds {limit} rad {(k + 1) * dt:.3f} s into trajectory #{index}"
                )
            if self.options.realtime and k % 10 == 9:
                self._pace(wall0, sim0)
        self.motion_time += trajectory.duration
        self._hold(trajectory.q_end, wall0, sim0)

    def _fault_step(self, index: int, duration: float, dt: float, n: int) -> int | None:
        o = self.options
        steps = []
        if o.fail_on_edge is not None and index == o.fail_on_edge:
            steps.append(int(o.fail_at_fraction * duration / dt))
        if o.fail_after_s is not None and self.motion_time + duration > o.fail_after_s:
            steps.append(int(max(0.0, o.fail_after_s - self.motion_time) / dt))
        return min(min(steps), max(n - 1, 0)) if steps else None

    def _fault(self, message: str) -> None:
        self.faulted = message
        self.data.ctrl[self.world.arm_actuators] = self.world.arm_q(self.data)
        raise BackendError(f"simulated robot fault: {message}")

    def _hold(self, q_end: np.ndarray, wall0: float, sim0: float) -> None:
        """Hold ``q_end`` until every object has stayed below the settle speeds for ``settle_window``
        (at least ``min_hold``, at most ``settle_time``). ``settle_seconds`` / ``settled`` record the last hold."""
        m, d, w = self.world.model, self.data, self.world
        d.ctrl[w.arm_actuators] = q_end
        dt = m.opt.timestep
        o = self.options
        min_steps, max_steps = int(round(o.min_hold / dt)), int(round(o.settle_time / dt))
        window = int(round(o.settle_window / dt))
        adr = w.object_dof_adr
        lin = adr[:, None] + np.arange(3)
        ang = adr[:, None] + np.arange(3, 6)
        lin2, ang2 = o.settle_linear_speed**2, o.settle_angular_speed**2
        calm = 0
        self.settled = False
        k = 0
        for k in range(max_steps):
            self._mujoco.mj_step(m, d)
            if o.realtime and k % 10 == 9:
                self._pace(wall0, sim0)
            at_rest = adr.size == 0 or bool(
                ((d.qvel[lin] ** 2).sum(axis=1) < lin2).all() and ((d.qvel[ang] ** 2).sum(axis=1) < ang2).all()
            )
            calm = calm + 1 if at_rest else 0
            if k + 1 >= min_steps and calm >= window:
                self.settled = True
                break
        self.settle_seconds = (k + 1) * dt

    def _pace(self, wall0: float, sim0: float) -> None:
        ahead = (self.data.time - sim0) - (time.perf_counter() - wall0)
        if ahead > 0:
            time.sleep(ahead)
