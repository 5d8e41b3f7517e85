"""Semantic risk: ordinal levels, weights r_i = w_level, and interchangeable estimators.

Estimators (all follow ``RiskEstimator``: ``assess(scene) -> RiskReport``):
``LabelTableEstimator`` (shipped table, offline default), ``ManualEstimator`` (levels in the
scene file), ``VLMEstimator`` (OpenAI-compatible chat-completions endpoint), and
``FallbackChain`` (each next estimator only for the previous one's fallbacks).
``apply_report`` writes a report into a scene; ``risks_vector`` gives the planner its r_i.
"""

from risk.cache import AssessmentCache, fingerprint
from risk.errors import (
    LabelTableError,
    RiskCacheError,
    RiskError,
    RiskNotAssessedError,
    VLMAnswerError,
    VLMConnectionError,
    VLMError,
    VLMHTTPError,
    VLMTimeoutError,
)
from risk.estimators import DEFAULT_LEVEL, FallbackChain, LabelTableEstimator, ManualEstimator
from risk.labels import LabelTable, is_generic_label, normalize_label
from risk.levels import RiskLevel, RiskWeights
from risk.report import ObjectAssessment, RiskEstimator, RiskReport, apply_report, format_risk_table, never_disturb_mask, risks_vector
from risk.vlm import ApiKey, VLMConfig, VLMEstimator

__all__ = [
    "ApiKey", "AssessmentCache", "DEFAULT_LEVEL", "FallbackChain", "LabelTable", "LabelTableError", "LabelTableEstimator", "ManualEstimator",
    "ObjectAssessment", "RiskCacheError", "RiskError", "RiskEstimator", "RiskLevel", "RiskNotAssessedError", "RiskReport",
    "RiskWeights", "VLMAnswerError", "VLMConfig", "VLMConnectionError", "VLMError", "VLMEstimator", "VLMHTTPError",
    "VLMTimeoutError", "apply_report", "fingerprint", "format_risk_table", "is_generic_label", "never_disturb_mask",
    "normalize_label", "risks_vector",
]
