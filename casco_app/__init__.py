"""The app, on the top floor: the ``casco-robot`` command line (:mod:`casco_app.cli`), the pipeline
perceive -> assess -> plan -> execute (:mod:`casco_app.pipeline`) and its configuration
(:mod:`casco_app.run_config`: one typed ``RunConfig`` read from one TOML document). It stands on
every other package; nothing imports it.

Every name below is importable from here and imported from its module on first use.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "run_pipeline": "casco_app.pipeline",
    "PipelineOptions": "casco_app.pipeline",
    "PipelineResult": "casco_app.pipeline",
    "PipelineError": "casco_app.pipeline",
    "TargetSpec": "casco_app.pipeline",
    "assess_risk": "casco_app.pipeline",
    "main": "casco_app.cli",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
