"""experiments package of casco-robot: scenario families, replay evaluation, benchmark runner, reports.

The names below are importable from here (``from experiments import tabletop_instance, replay_path``)
and imported from their module on first use.

- ``tabletop``, ``tabletop_instance``, ``shelf_instance``: seeded scene generators (a Scene in
  the world frame, lengths in m); ``benchmark_instance(family, i)``: the i-th verified
  benchmark instance (``experiments/instances.json``).
- ``replay_path(scene, vertex_configs, path, risks)``: a path executed from the initial scene in
  a fresh simulation (every edge simulated), the evaluation every method is judged by.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "tabletop": "experiments.scenarios",
    "tabletop_instance": "experiments.scenarios",
    "shelf_instance": "experiments.scenarios",
    "benchmark_instance": "experiments.instances",
    "replay_path": "experiments.replay",
    "ReplayResult": "experiments.replay",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
