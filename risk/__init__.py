"""Semantic risk: ordinal levels, weights r_i = w_level, and interchangeable estimators.

Estimators (all follow ``RiskEstimator``: ``assess(scene) -> RiskReport``):
``LabelTableEstimator`` (shipped table, offline default), ``ManualEstimator`` (levels in the
scene file), ``VLMEstimator`` (OpenAI-compatible chat-completions endpoint), and
``FallbackChain`` (each next estimator only for the previous one's fallbacks).
``apply_report`` writes a report into a scene; ``risks_vector`` gives the planner its r_i.

Every name below is importable from here and imported from its module on first use, so
``import risk`` stays cheap.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "AssessmentCache": "risk.cache",
    "fingerprint": "risk.cache",
    "LabelTableError": "risk.errors",
    "RiskCacheError": "risk.errors",
    "RiskError": "risk.errors",
    "RiskNotAssessedError": "risk.errors",
    "VLMAnswerError": "risk.errors",
    "VLMConnectionError": "risk.errors",
    "VLMError": "risk.errors",
    "VLMHTTPError": "risk.errors",
    "VLMTimeoutError": "risk.errors",
    "DEFAULT_LEVEL": "risk.estimators",
    "FallbackChain": "risk.estimators",
    "LabelTableEstimator": "risk.estimators",
    "ManualEstimator": "risk.estimators",
    "LabelTable": "risk.labels",
    "is_generic_label": "risk.labels",
    "normalize_label": "risk.labels",
    "RiskLevel": "risk.levels",
    "RiskWeights": "risk.levels",
    "ObjectAssessment": "risk.report",
    "RiskEstimator": "risk.report",
    "RiskReport": "risk.report",
    "apply_report": "risk.report",
    "format_risk_table": "risk.report",
    "never_disturb_mask": "risk.report",
    "risks_vector": "risk.report",
    "ApiKey": "risk.vlm",
    "VLMConfig": "risk.vlm",
    "VLMEstimator": "risk.vlm",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
