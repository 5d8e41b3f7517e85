"""Where and how to ask the VLM: ``VLMConfig`` (endpoint, model, key, deadlines, retries, the answer's
format), the environment variables it reads (``VLMConfig.from_env``) and ``ApiKey``, a key that does
not show itself. The estimator (:mod:`risk.vlm`) and the transport (:mod:`risk.vlm_client`) both read
it; ``risk.vlm`` still exports every name.
"""

from __future__ import annotations

import os
import urllib.parse
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NoReturn

from casco_robot.errors import ConfigError
from risk.vlm_answer import ANSWER_MAX_TOKENS, RESPONSE_FORMATS

ENV_BASE_URL = "CASCO_VLM_BASE_URL"
ENV_MODEL = "CASCO_VLM_MODEL"
ENV_API_KEY = "CASCO_VLM_API_KEY"
ENV_API_KEY_FALLBACK = "OPENAI_API_KEY"
ENV_TIMEOUT = "CASCO_VLM_TIMEOUT"
ENV_IMAGES = "CASCO_VLM_IMAGES"
ENV_SYSTEM_ROLE = "CASCO_VLM_SYSTEM_ROLE"

# A request's timeout is a deadline for all of it (connect, headers, body), at most an hour.
MAX_TIMEOUT_S = 3600.0


class ApiKey:
    """An API key that does not show itself: repr/str give ``***``, JSON and pickle refuse it."""

    __slots__ = ("_value",)

    def __init__(self, value: str) -> None:
        if not isinstance(value, str) or not value.strip():
            raise ConfigError("API key must be a non-empty string")
        self._value = value.strip()

    def reveal(self) -> str:
        return self._value

    def __repr__(self) -> str:
        return "ApiKey('***')"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ApiKey) and other._value == self._value

    def __hash__(self) -> int:
        return hash(("ApiKey", self._value))

    def __reduce__(self) -> NoReturn:
        raise TypeError("API keys are not serializable")


@dataclass(frozen=True)
class VLMConfig:
    """Where and how to ask the VLM.

    Fields:
    - ``base_url``: endpoint root, e.g. ``https://api.openai.com/v1`` or ``http://127.0.0.1:11434/v1``;
      ``/chat/completions`` is appended.
    - ``model``: model name as the server knows it.
    - ``api_key``: sent as ``Authorization: Bearer``; None for local servers that need none.
    - ``timeout_s``: deadline of each request, connect to the last byte of the answer (s, at most an hour).
    - ``max_answer_attempts``: requests allowed per object for a valid answer (malformed or out-of-range answers are retried).
    - ``http_retries``: extra attempts after HTTP 5xx/429 (and timeouts if ``retry_on_timeout``).
    - ``retry_backoff_s``: first backoff between HTTP retries, doubled each time.
    - ``response_format``: the first structured-output form asked for, one of ``RESPONSE_FORMATS``:
      ``json_schema`` (OpenAI strict schema, the default), ``json_object_schema``
      (``{"type": "json_object", "schema": ...}``, llama-cpp-python), ``json_object`` (JSON, no
      schema) or ``none``. A server that refuses the form (an HTTP 4xx/5xx naming
      ``response_format``, ``json_schema``, ``json_object`` or ``schema``) gets the request again with
      the next form, remembered for the session. A server that rejects a request with HTTP 400 naming
      ``max_tokens`` or ``temperature`` gets it again without that parameter (``max_completion_tokens``
      instead of ``max_tokens``); an unexplained 400 drops ``response_format`` once, then is an error.
    - ``temperature``, ``max_tokens``: sampling controls (0 for reproducibility; ``ANSWER_MAX_TOKENS``,
      what the answer's schema needs).
    - ``max_image_side``: crops larger than this (pixels) are downscaled before sending.
    - ``images``: send the crop; False for a text-only model, which gets the label and the scene
      context it can use (size, mass, height above the robot's base, nearby objects) instead.
    - ``system_role``: send the instructions as a system message; False puts them at the top of the
      user turn (what Gemma's own chat template does), for chat formats that drop system messages.
    """

    base_url: str
    model: str
    api_key: ApiKey | None = field(default=None, compare=False)
    timeout_s: float = 60.0
    max_answer_attempts: int = 3
    http_retries: int = 2
    retry_backoff_s: float = 1.0
    retry_on_timeout: bool = True
    response_format: str = "json_schema"
    temperature: float = 0.0
    max_tokens: int = ANSWER_MAX_TOKENS
    max_image_side: int = 512
    images: bool = True
    system_role: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.api_key, str):
            object.__setattr__(self, "api_key", ApiKey(self.api_key))
        if self.api_key is not None and not isinstance(self.api_key, ApiKey):
            raise ConfigError("VLMConfig.api_key must be a string, an ApiKey or None")
        u = urllib.parse.urlsplit(self.base_url or "")
        if u.scheme not in ("http", "https") or not u.hostname:
            raise ConfigError(
                f"VLM base_url must be an http:// or https:// URL, got {self.base_url!r} (set {ENV_BASE_URL} or --vlm-base-url)"
            )
        if u.username or u.password:
            raise ConfigError(f"VLM base_url must not contain credentials; put the key in {ENV_API_KEY}")
        if u.query or u.fragment:
            raise ConfigError(
                "VLM base_url must not have a query string or fragment ('/chat/completions' is appended to its path)"
            )
        if not isinstance(self.model, str) or not self.model.strip():
            raise ConfigError(
                f"VLM model must be a non-empty string, got {self.model!r} (set {ENV_MODEL} or --vlm-model)"
            )
        for name in ("timeout_s", "max_tokens", "max_image_side"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ConfigError(f"VLMConfig.{name} must be > 0, got {v!r}")
        if not self.timeout_s <= MAX_TIMEOUT_S:  # inf, 1e12: a socket cannot wait that long (OverflowError)
            raise ConfigError(
                f"VLM timeout (--vlm-timeout, {ENV_TIMEOUT}) must be a finite number of seconds in "
                f"(0, {MAX_TIMEOUT_S:g}], got {self.timeout_s:g}"
            )
        if (
            isinstance(self.max_answer_attempts, bool)
            or not isinstance(self.max_answer_attempts, int)
            or self.max_answer_attempts < 1
        ):
            raise ConfigError(
                f"VLMConfig.max_answer_attempts must be an integer >= 1, got {self.max_answer_attempts!r}"
            )
        if isinstance(self.http_retries, bool) or not isinstance(self.http_retries, int) or self.http_retries < 0:
            raise ConfigError(f"VLMConfig.http_retries must be an integer >= 0, got {self.http_retries!r}")
        if self.response_format not in RESPONSE_FORMATS:
            raise ConfigError(
                f"VLMConfig.response_format must be one of {', '.join(RESPONSE_FORMATS)}, got {self.response_format!r}"
            )
        for name in ("images", "system_role"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"VLMConfig.{name} must be true or false, got {getattr(self, name)!r}")
        for name, high, valid in (
            ("retry_backoff_s", float("inf"), "a finite number >= 0"),
            ("temperature", 2.0, "a number in [0, 2]"),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v <= high and v < float("inf")):
                raise ConfigError(f"VLMConfig.{name} must be {valid}, got {v!r}")

    @property
    def url(self) -> str:
        return self.base_url.rstrip("/") + "/chat/completions"

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> VLMConfig:
        """Config from the environment (CASCO_VLM_BASE_URL, CASCO_VLM_MODEL, CASCO_VLM_API_KEY or
        OPENAI_API_KEY, CASCO_VLM_TIMEOUT, CASCO_VLM_IMAGES=0 for a text-only model,
        CASCO_VLM_SYSTEM_ROLE=0 for a chat format without system messages); keyword overrides that
        are not None win."""
        env = os.environ if env is None else env
        kw = {k: v for k, v in overrides.items() if v is not None}
        kw.setdefault("base_url", env.get(ENV_BASE_URL, ""))
        kw.setdefault("model", env.get(ENV_MODEL, ""))
        if "api_key" not in kw:
            key = env.get(ENV_API_KEY) or env.get(ENV_API_KEY_FALLBACK)
            kw["api_key"] = key or None
        if "timeout_s" not in kw and env.get(ENV_TIMEOUT):
            try:
                kw["timeout_s"] = float(env[ENV_TIMEOUT])
            except ValueError:
                raise ConfigError(f"{ENV_TIMEOUT} must be a number of seconds, got {env[ENV_TIMEOUT]!r}") from None
            if not 0 < kw["timeout_s"] <= MAX_TIMEOUT_S:
                raise ConfigError(
                    f"{ENV_TIMEOUT} must be a finite number of seconds in (0, {MAX_TIMEOUT_S:g}], got {env[ENV_TIMEOUT]!r}"
                )
        for var, name, what in (
            (ENV_IMAGES, "images", "send crops or not"),
            (ENV_SYSTEM_ROLE, "system_role", "send a system message or not"),
        ):
            if name not in kw and env.get(var, "").strip():
                flag = env[var].strip().lower()
                if flag not in ("0", "1", "true", "false", "yes", "no"):
                    raise ConfigError(f"{var} must be 1 or 0 ({what}), got {env[var]!r}")
                kw[name] = flag in ("1", "true", "yes")
        return cls(**kw)
