"""Execution: robot backends behind one protocol, and the executor with discrepancy-triggered replanning.

- :mod:`execution.backend`: ``RobotBackend`` protocol, ``validate_trajectory`` (the 1 kHz limit
  check every backend runs before moving), ``BackendError``.
- :mod:`execution.sim_backend`: ``SimulatedBackend`` (MuJoCo world of a perturbed true scene),
  ``Perturbation``, ``SimOptions``.
- :mod:`execution.franka_backend`: ``FrankaBackend`` on pylibfranka (extra ``casco-robot[franka]``).
- :mod:`execution.executor`: ``Plan``, ``Executor``, ``ExecutorOptions``, ``ExecutionReport``.

Modules are imported explicitly (``from execution.executor import Executor``) so that importing
the package never needs MuJoCo or pylibfranka.
"""
