"""Settings of the executor (:mod:`execution.executor`, which exports ``ExecutorOptions`` too): the
``[executor]`` table of the configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass

from casco_robot.errors import ConfigError
from casco_robot.robot_settings import RobotSettings, shared_robot
from execution.backend import TrajectoryCheck


@dataclass
class ExecutorOptions:
    """Settings of the executor.

    ``robot``: the robot section (read, not copied): its speed factor and arm time every edge, the
    planner's, so what was predicted is what is executed. ``discrepancy_position`` (m) / ``discrepancy_rotation``
    (rad): the threshold delta on the largest object error against the prediction.
    ``displacement_position`` / ``displacement_rotation``: the displacement tolerance against the
    episode-start arrangement (the planner's). ``max_replans``: replans allowed per run.
    ``log_rate_hz``: rate of robot poses logged to Rerun. ``check``: the trajectory check.
    ``start_tolerance``: largest joint distance (rad) between the robot and the plan's first vertex
    for the plan to start where the arm stands. ``move_to_start``: farther off, move the arm to the
    first vertex along the straight joint segment, checked against the static obstacles (the
    executor's ``static_check``) and timed by the shared law at ``start_move_speed`` (a speed factor:
    this move is no plan's edge, the planner predicted nothing of it); False (or no ``static_check``):
    refuse to start.
    ``max_recoveries``: backend faults recovered per run (recover, back off, replan with the edge
    blocked); 0: a fault stops the run.
    ``resync_tolerance``: largest joint distance (rad) between the measured joints and the vertex an
    edge starts from (an arm a contact held off its last vertex); the edge then starts from the
    measured joints. Farther off, the run stops with a fault.
    """

    robot: RobotSettings = shared_robot()
    discrepancy_position: float = 0.02
    discrepancy_rotation: float = math.radians(15.0)
    displacement_position: float = 0.01
    displacement_rotation: float = math.radians(10.0)
    max_replans: int = 3
    log_rate_hz: float = 30.0
    check: TrajectoryCheck | None = None
    start_tolerance: float = 1e-2
    resync_tolerance: float = 0.1
    max_recoveries: int = 2
    move_to_start: bool = True
    start_move_speed: float = 0.2

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field (also when filled from a config file)."""
        for name in (
            "discrepancy_position",
            "discrepancy_rotation",
            "displacement_position",
            "displacement_rotation",
            "log_rate_hz",
            "start_tolerance",
            "resync_tolerance",
            "start_move_speed",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < math.inf:
                raise ConfigError(f"ExecutorOptions.{name} must be a finite number > 0, got {v!r}")
        if self.start_move_speed > 1:
            raise ConfigError(f"ExecutorOptions.start_move_speed must lie in (0, 1], got {self.start_move_speed!r}")
        if not isinstance(self.move_to_start, bool):
            raise ConfigError(f"ExecutorOptions.move_to_start must be true or false, got {self.move_to_start!r}")
        for name in ("max_replans", "max_recoveries"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"ExecutorOptions.{name} must be an integer >= 0, got {v!r}")
