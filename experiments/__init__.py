"""experiments package of casco-robot: scenario families, replay evaluation, benchmark runner, reports.

The names below are importable from here (``from experiments import tabletop_instance, replay_path``)
and imported from their module on first use.

- ``tabletop``, ``tabletop_instance``, ``shelf_instance``: seeded scene generators (a Scene in
  the world frame, lengths in m); ``benchmark_instance(family, i)``: the i-th verified
  benchmark instance (``experiments/instances.json``).
- ``replay_path(scene, vertex_configs, path, risks)``: a path executed from the initial scene in
  a fresh simulation (every edge simulated), the evaluation every method is judged by.
"""

_EXPORTS = {
    "tabletop": "experiments.scenarios",
    "tabletop_instance": "experiments.scenarios",
    "shelf_instance": "experiments.scenarios",
    "benchmark_instance": "experiments.instances",
    "replay_path": "experiments.replay",
    "ReplayResult": "experiments.replay",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    # Lazy attribute access (PEP 562): `import PKG` stays cheap, the module that defines a name
    # is imported the first time the name is used (submodules too, as eager imports allowed).
    import importlib

    module = _EXPORTS.get(name)
    if module is None:
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as e:
            if e.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
