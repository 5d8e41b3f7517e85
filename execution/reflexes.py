"""The Franka's collision reflex thresholds from one contact-force limit (N), shared by both Franka backends.

The planner's ``blocked`` rule and the robot use one number, the contact force limit
(``RolloutOptions.force_limit``, ``[rollout] force_limit``): a plan never needs a push the arm
would be stopped on. libfranka's ``set_collision_behavior`` takes four groups of thresholds on
the *estimated external* load: joint torques (7, Nm) and Cartesian wrench at the stiffness frame
(6: N, N, N, Nm, Nm, Nm), each with a lower (contact: only flags the robot state) and an upper
(collision: the reflex that stops the arm and puts it in error) value.

- Cartesian force: upper = the reflex force; the moments allow that force on a 0.1 m lever
  (a contact on the side of the hand).
- Joint torques: the torque the reflex force exerts on joint i at the longest lever from its axis
  to the hand (``LEVER_ARMS``, found by sampling the Panda's joint space), but at most
  ``TORQUE_FRACTION`` of the joint's torque limit. A threshold at the torque limit itself would
  switch the joint-side detection off (no external torque estimate reaches it before the joint
  saturates), and contacts on the links, which the Cartesian estimate at the hand misreads, would
  go unnoticed.
- Lower (contact) thresholds equal the upper ones, as before: nothing acts on the contact flags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from casco_robot.errors import ConfigError
from casco_robot.robot import TAU_MAX

# m: the longest distance from joint i's axis to the hand's TCP over 20,000 uniform samples of the
# Panda's joint space (0.946 0.946 0.703 0.621 0.228 0.228 0.0), with 0.1 m for joint 7 (a contact
# on a finger or the side of the hand, off the flange axis).
LEVER_ARMS = (0.95, 0.95, 0.71, 0.63, 0.23, 0.23, 0.10)
HAND_LEVER = 0.1  # m, lever of the Cartesian moment thresholds
TORQUE_FRACTION = 0.8  # joint-torque thresholds stay at or below this share of the torque limits
DEFAULT_FORCE_LIMIT = 100.0  # N, used by the franky backend when the configuration sets none


@dataclass(frozen=True)
class CollisionThresholds:
    """The arguments of ``set_collision_behavior(lower_torque, upper_torque, lower_force, upper_force)``."""

    lower_torque: tuple[float, ...]
    upper_torque: tuple[float, ...]
    lower_force: tuple[float, ...]
    upper_force: tuple[float, ...]

    def as_lists(self) -> tuple[list[float], list[float], list[float], list[float]]:
        return list(self.lower_torque), list(self.upper_torque), list(self.lower_force), list(self.upper_force)


def check_force_limit(force_limit: float, what: str = "force_limit") -> float:
    """``force_limit`` as a float; ConfigError unless it is a finite number > 0 (N)."""
    if isinstance(force_limit, bool) or not isinstance(force_limit, (int, float)):
        raise ConfigError(f"{what} must be a number of newtons > 0, got {force_limit!r}")
    f = float(force_limit)
    if not (f > 0.0 and math.isfinite(f)):
        raise ConfigError(f"{what} must be a finite number of newtons > 0, got {force_limit!r}")
    return f


def collision_thresholds(reflex_force: float) -> CollisionThresholds:
    """Thresholds whose collision reflex fires at ``reflex_force`` N at the hand (see the module docstring)."""
    f = check_force_limit(reflex_force, "reflex force")
    upper_torque = tuple(min(f * r, TORQUE_FRACTION * float(t)) for r, t in zip(LEVER_ARMS, TAU_MAX))
    upper_force = (f, f, f, HAND_LEVER * f, HAND_LEVER * f, HAND_LEVER * f)
    return CollisionThresholds(upper_torque, upper_torque, upper_force, upper_force)
