"""The executor's observer on a camera: after an edge, capture frames (until the scene is still, by
the robot section's settle rule) and track every object in them (:mod:`perception.tracking`);
and the capture of the simulated true world, which the demo and the experiments observe through
the simulated camera.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from casco_robot.scene import Arrangement, Scene
from perception.frames import Frame
from perception.observation import Observation
from perception.settle import FrameSettle, SettleReport, wait_until_still

if TYPE_CHECKING:
    from perception.simcamera import SimulatedCamera
    from perception.tracking import ObjectTracker


class TrackingLog(Protocol):
    """What ``CameraObserver`` logs to (``casco_robot.rerun_log.RerunLog``): tracked poses and events."""

    enabled: bool

    def log_tracking(
        self,
        seconds: float,
        k: int,
        frame: Frame,
        observation: Observation,
        predicted: Arrangement | None,
        names: Sequence[str],
    ) -> None: ...

    def log_event(self, seconds: float, text: str, level: str = "INFO") -> None: ...


@dataclass
class CameraObserver:
    """The executor's observer on a camera: capture frames after an edge, track every object.

    ``capture()`` returns the frames of the moment (a RealSense read, or the simulated camera
    rendering the simulated true world). ``joints()`` reads the arm's joints (the backend's
    ``read_joints``), so the arm's points are masked; None: not masked. ``rerun`` logs tracked
    poses beside the predicted ones on the ``time`` timeline, with the frame they came from.
    ``settle``: before tracking, capture until the scene is still by the robot section's settle
    rule on a camera (perception.settle; ``settle_reports`` keeps each wait, and a wait that
    reached the cap is logged as a warning); None: track the first capture (the simulated robot
    holds its vertex until the physics is at rest before it is observed). ``now``: the cap's clock.
    """

    tracker: ObjectTracker
    capture: Callable[[], list[Frame]]
    rerun: TrackingLog | None = None
    joints: Callable[[], np.ndarray] | None = None
    observations: list[Observation] = field(default_factory=list)
    capture_seconds: list[float] = field(default_factory=list)
    settle: FrameSettle | None = None
    now: Callable[[], float] = time.monotonic
    settle_reports: list[SettleReport] = field(default_factory=list)

    def __call__(self, predicted: Arrangement | None = None, clock: float | None = None) -> Observation:
        """The observation (its ``arrangement``, and ``lost``: the objects that vanished or fell, which the executor counts displaced)."""
        t = time.perf_counter()
        waited = None
        if self.settle is None:
            frames = self.capture()
        else:
            frames, waited = wait_until_still(self.capture, self.settle, self.now)
            self.settle_reports.append(waited)
        q = None if self.joints is None else np.asarray(self.joints(), dtype=float)
        self.capture_seconds.append(time.perf_counter() - t)
        obs = self.tracker.observe(frames, predicted, q)
        self.observations.append(obs)
        log = self.rerun
        if log is not None and getattr(log, "enabled", False) and clock is not None:
            log.log_tracking(
                clock, len(self.observations) - 1, frames[-1], obs, predicted, self.tracker.scene.object_names
            )
            if waited is not None and not waited.still:
                log.log_event(
                    clock,
                    f"camera: the scene was not still after {waited.seconds:.1f} s ({waited.frames} frames, depth "
                    f"still changing by {waited.motion * 1000:.1f} mm between frames); observed anyway",
                    "WARN",
                )
            for e in obs.events():
                log.log_event(clock, f"camera: {e}", "WARN")
        return obs


class MujocoWorld(Protocol):
    """What perception reads of a ``casco_robot.world.World``: the objects' poses in a MuJoCo data."""

    def get_arrangement(self, data: Any) -> Arrangement: ...


class SimulatedWorld(Protocol):
    """What ``simulated_capture`` reads of a simulated robot backend (``execution.sim_backend.SimulatedBackend``):
    its MuJoCo world and data, the scene it simulates and the arm's joints."""

    @property
    def world(self) -> MujocoWorld: ...

    @property
    def data(self) -> Any: ...  # the world's mujoco.MjData

    @property
    def scene(self) -> Scene: ...

    def read_joints(self) -> np.ndarray: ...


def simulated_capture(camera: SimulatedCamera, backend: SimulatedWorld, arm: bool = True) -> Callable[[], list[Frame]]:
    """Frames of the simulated true world: ``camera`` renders ``backend``'s scene with its objects where
    the physics has them now (not the ground-truth arrangement handed to the executor), and the arm
    at its joints (``arm``)."""

    def capture() -> list[Frame]:
        x = backend.world.get_arrangement(backend.data)
        q = backend.read_joints() if arm else None
        return [camera.render(backend.scene.with_arrangement(x), timestamp=float(backend.data.time), arm_q=q)]

    return capture
