"""experiments package of casco-robot: replay evaluation, benchmark runner, reports, topic benchmarks.

The names below are importable from here (``from experiments import replay_path``) and imported
from their module on first use. The scene families the benchmarks draw from (``tabletop_instance``,
``shelf_instance``, ``benchmark_instance``) live one floor down, in :mod:`casco_robot.scenarios`
and :mod:`casco_robot.instances`, where the demo and the examples take them too.

- ``replay_path(scene, vertex_configs, path, risks)``: a path executed from the initial scene in
  a fresh simulation (every edge simulated), the evaluation every method is judged by.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "replay_path": "experiments.replay",
    "ReplayResult": "experiments.replay",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
