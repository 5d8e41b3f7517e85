"""Execution: robot backends behind one protocol, and the executor with discrepancy-triggered replanning.

The names a user needs, importable from here (``from execution import Executor, SimulatedBackend``);
each is imported from its module on first use, so ``import execution`` needs neither MuJoCo nor
pylibfranka.

- :mod:`execution.backend`: ``RobotBackend`` protocol, ``validate_trajectory`` (the 1 kHz limit
  check every backend runs before moving), ``TrajectoryCheck``, ``BackendError``.
- :mod:`execution.sim_backend`: ``SimulatedBackend`` (MuJoCo world of a perturbed true scene),
  ``Perturbation``, ``perturb_scene``, ``SimOptions``.
- :mod:`execution.franka_backend`: ``FrankaBackend`` on pylibfranka (extra ``casco-robot[franka]``).
- :mod:`execution.executor`: ``Plan``, ``Executor``, ``ExecutorOptions``, ``ExecutionReport``,
  ``EdgeRecord``, ``ReplanRecord``, ``RecoveryRecord``.
- :mod:`execution.safety`: ``SegmentChecker`` (the static check of the motions the roadmap did
  not certify: the move to a plan's start, re-sync segments, back-offs), ``plan_preview``.
- :mod:`execution.replanning`: ``PlannerReplanner`` (the executor's replan callable on a
  ``planning.Planner``: blocked edges, vanished objects left out), ``execution_plan``.

Conventions: joint configurations in rad (7 arm joints), object poses in the world frame, times
on the execution clock in s (sum of executed trajectory durations), discrepancy thresholds in m
and rad; object sets are bitmasks in scene order, as in :mod:`planning.transition`.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "RobotBackend": "execution.backend",
    "BackendError": "execution.backend",
    "TrajectoryCheck": "execution.backend",
    "validate_trajectory": "execution.backend",
    "SimulatedBackend": "execution.sim_backend",
    "SimOptions": "execution.sim_backend",
    "Perturbation": "execution.sim_backend",
    "perturb_scene": "execution.sim_backend",
    "FrankaBackend": "execution.franka_backend",
    "FrankaOptions": "execution.franka_backend",
    "FrankaUnavailable": "execution.franka_backend",
    "Plan": "execution.executor",
    "Executor": "execution.executor",
    "ExecutorOptions": "execution.executor",
    "ExecutionReport": "execution.executor",
    "ExecutionError": "execution.executor",
    "EdgeRecord": "execution.executor",
    "ReplanRecord": "execution.executor",
    "RecoveryRecord": "execution.executor",
    "SegmentChecker": "execution.safety",
    "plan_preview": "execution.safety",
    "PlannerReplanner": "execution.replanning",
    "execution_plan": "execution.replanning",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
