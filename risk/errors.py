"""Errors of the risk package. Every message names the object, file or field that was wrong."""

from __future__ import annotations

from casco_robot.errors import CascoError


class RiskError(CascoError):
    """Base class of risk-estimation errors."""


class RiskNotAssessedError(RiskError):
    """Objects have no risk level yet (run an estimator first, or set levels in the scene file)."""

    def __init__(self, names: list[str], hint: str) -> None:
        self.names = list(names)
        super().__init__(f"objects without a risk level: {self.names}; {hint}")


class LabelTableError(RiskError):
    """The label table file is malformed. Names the file and the entry."""

    def __init__(self, file: str, field: str, problem: str) -> None:
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{self.file}: {field}: {problem}")


class RiskCacheError(RiskError):
    """An assessment cache file is malformed. Names the file and the entry."""

    def __init__(self, file: str, field: str, problem: str) -> None:
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{self.file}: {field}: {problem}")


class VLMError(RiskError):
    """The VLM estimator could not assess an object. Never carries the API key.

    ``object_name`` names the object, ``status`` is the HTTP status when there was one,
    ``attempts`` how many requests were made for this object.
    """

    def __init__(self, object_name: str, message: str, status: int | None = None, attempts: int = 0) -> None:
        self.object_name = object_name
        self.status = status
        self.attempts = attempts
        super().__init__(f"VLM assessment of object '{object_name}' failed: {message}")


class VLMAnswerError(VLMError):
    """Every answer was malformed or out of range (schema: {"level": 0..4, "rationale": str})."""


class VLMHTTPError(VLMError):
    """The endpoint answered with an HTTP error status."""


class VLMTimeoutError(VLMError):
    """The endpoint did not answer within the configured timeout."""


class VLMConnectionError(VLMError):
    """The endpoint could not be reached (refused, DNS, TLS, redirect refused)."""
