"""The robot section: what the planner, the executor and both backends must agree on about the arm.

One ``RobotSettings`` (the ``[robot]`` table of the configuration) is handed to the planner's
rollouts, the executor, the simulated backend and the Franka backend; none of them keeps a copy
of its values. It names:

- the robot model, whose joint ranges and velocity, acceleration, jerk and torque limits
  (``ArmLimits``: Franka's datasheets, and for the FR3 its URDF's position-based velocity limits,
  which libfranka's rate limiter enforces) bound the roadmap, the time law and the 1 kHz check;
- the speed factor of the one time law (velocity x f, acceleration x f^2, jerk x f^3), so what the
  planner simulated is what the arm executes;
- the force limit: the largest robot-object contact force a plan may need. The planner's blocked
  rule and the Franka's collision thresholds come from this one value;
- the settle rule: after an edge the arm holds its vertex until every object is at rest (all
  speeds below the thresholds for the window), capped by a safety net. The rollouts, the
  simulated backend before it observes, and the real robot (by consecutive camera frames)
  use the same rule.

Kinematics and collision geometry are the Panda's (example-robot-data) for both models: the FR3
has the same Denavit-Hartenberg parameters; its links differ by millimetres.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np

from casco_robot.errors import ConfigError

RobotModel = Literal["panda", "fr3"]


@dataclass(frozen=True)
class ArmLimits:
    """One arm model's joint limits (rad, rad/s, rad/s^2, rad/s^3, N m), joints 1..7.

    ``decel`` and ``velocity_offset``: the FR3's position-based velocity limit (its URDF's
    ``position_based_velocity_limits``): near a joint's range end the admissible speed is
    ``min(v_max, max(0, sqrt(2 decel d) - velocity_offset))`` with ``d`` the distance to the end
    the joint moves towards. None: the velocity limit does not depend on the position (Panda).
    """

    name: str
    q_min: tuple[float, ...]
    q_max: tuple[float, ...]
    v_max: tuple[float, ...]
    a_max: tuple[float, ...]
    j_max: tuple[float, ...]
    tau_max: tuple[float, ...]
    decel: tuple[float, ...] | None = None
    velocity_offset: tuple[float, ...] | None = None

    def velocity_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) admissible joint velocities at configurations ``q`` (..., 7)."""
        q = np.asarray(q, dtype=float)
        v = np.broadcast_to(np.asarray(self.v_max), q.shape)
        if self.decel is None or self.velocity_offset is None:
            return -v, v.copy()
        d2 = 2.0 * np.asarray(self.decel)
        off = np.asarray(self.velocity_offset)
        up = np.minimum(v, np.maximum(0.0, np.sqrt(np.maximum(0.0, d2 * (np.asarray(self.q_max) - q))) - off))
        lo = np.minimum(v, np.maximum(0.0, np.sqrt(np.maximum(0.0, d2 * (q - np.asarray(self.q_min)))) - off))
        return -lo, up


# Franka Emika Panda: the datasheet's joint space limits (libfranka's rate_limiting.h agrees).
PANDA = ArmLimits(
    name="panda",
    q_min=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
    q_max=(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
    v_max=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    a_max=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    j_max=(7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    tau_max=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
)

# Franka Research 3: joint ranges, velocities and position-based velocity limits from Franka's
# FR3 description (franka_description's URDF); acceleration 10 rad/s^2 and jerk 5000 rad/s^3 per
# joint from the FR3 datasheet.
FR3 = ArmLimits(
    name="fr3",
    q_min=(-2.9007, -1.8361, -2.9007, -3.0770, -2.8763, 0.4398, -3.0508),
    q_max=(2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508),
    v_max=(2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
    a_max=(10.0,) * 7,
    j_max=(5000.0,) * 7,
    tau_max=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
    decel=(6.0, 2.585, 3.5, 4.0, 17.0, 5.5, 17.0),
    velocity_offset=(0.652, 0.25, 0.2005, 0.3542, 0.5738, 0.4885, 0.4592),
)

ARM_MODELS: dict[str, ArmLimits] = {"panda": PANDA, "fr3": FR3}


@dataclass
class RobotSettings:
    """The ``[robot]`` table (see the module docstring).

    ``model``: "panda" or "fr3". ``speed_factor``: the time law's scale in (0, 1].
    ``force_limit``: the largest robot-object contact force (N) a plan may need, None for no
    limit (simulation only: the real robot needs one). ``settle_linear_speed`` (m/s),
    ``settle_angular_speed`` (rad/s), ``settle_window`` (s): every object below both speeds for
    the window = at rest; ``settle_still_window`` (s): or no object moved beyond the snap
    thresholds for this long (a can rocking in its contacts); ``settle_cap`` (s): the safety net.
    ``settle_frame_motion`` (m) and ``settle_frames``: on a camera, at rest = that many
    consecutive frames whose tracked objects moved less than this between frames.
    """

    model: RobotModel = "panda"
    speed_factor: float = 0.5
    force_limit: float | None = None
    settle_linear_speed: float = 0.002
    settle_angular_speed: float = 0.05
    settle_window: float = 0.1
    settle_still_window: float = 0.5
    settle_cap: float = 20.0
    settle_frame_motion: float = 0.002
    settle_frames: int = 3

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """ConfigError naming the value that is out of range."""
        if self.model not in ARM_MODELS:
            raise ConfigError(f"RobotSettings.model must be one of {sorted(ARM_MODELS)}, got {self.model!r}")
        if not (isinstance(self.speed_factor, (int, float)) and 0 < self.speed_factor <= 1):
            raise ConfigError(f"RobotSettings.speed_factor must lie in (0, 1], got {self.speed_factor!r}")
        if self.force_limit is not None and not (self.force_limit > 0 and math.isfinite(self.force_limit)):
            raise ConfigError(f"RobotSettings.force_limit must be a force > 0 N (or unset), got {self.force_limit!r}")
        for name in (
            "settle_linear_speed",
            "settle_angular_speed",
            "settle_window",
            "settle_still_window",
            "settle_cap",
            "settle_frame_motion",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 and math.isfinite(v)):
                raise ConfigError(f"RobotSettings.{name} must be > 0, got {v!r}")
        if self.settle_window > self.settle_cap:
            raise ConfigError(
                f"RobotSettings.settle_window ({self.settle_window} s) must not exceed settle_cap ({self.settle_cap} s)"
            )
        if isinstance(self.settle_frames, bool) or not isinstance(self.settle_frames, int) or self.settle_frames < 2:
            raise ConfigError(f"RobotSettings.settle_frames must be an integer >= 2, got {self.settle_frames!r}")

    @property
    def arm(self) -> ArmLimits:
        """The model's joint limits."""
        return ARM_MODELS[self.model]


# What the robot section decides in the options of its consumers: (consumer table, field) -> the
# RobotSettings field. The configuration file sets them in [robot] only; ``from_robot`` writes them.
ROBOT_DECIDES: dict[tuple[str, str], str] = {
    ("planner.rollout", "speed_factor"): "speed_factor",
    ("planner.rollout", "force_limit"): "force_limit",
    ("planner.rollout", "settle_linear_speed"): "settle_linear_speed",
    ("planner.rollout", "settle_angular_speed"): "settle_angular_speed",
    ("planner.rollout", "settle_window"): "settle_window",
    ("planner.rollout", "settle_still_window"): "settle_still_window",
    ("planner.rollout", "settle_cap"): "settle_cap",
    ("executor", "speed_factor"): "speed_factor",
    ("sim", "settle_linear_speed"): "settle_linear_speed",
    ("sim", "settle_angular_speed"): "settle_angular_speed",
    ("sim", "settle_window"): "settle_window",
    ("sim", "settle_time"): "settle_cap",
    ("franka", "force_limit"): "force_limit",
}

T = TypeVar("T")


def decided_fields(table: str) -> dict[str, str]:
    """Fields of consumer ``table`` that the robot section decides: field -> RobotSettings field."""
    return {f: r for (t, f), r in ROBOT_DECIDES.items() if t == table}


def from_robot(robot: RobotSettings, options: T, table: str) -> T:
    """``options`` (the consumer ``table``'s option object) with the robot section's values."""
    values = {f: getattr(robot, r) for f, r in decided_fields(table).items()}
    if all(getattr(options, f) == v for f, v in values.items()):
        return options
    return dataclasses.replace(options, **values)  # type: ignore[type-var]
