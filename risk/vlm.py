"""VLM risk estimator over an OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama, llama.cpp).

For each object the estimator POSTs ``{base_url}/chat/completions`` with the object's color
crop (a base64 PNG data URL in an ``image_url`` content part) and its label as a hint, and
asks for the *consequence of disturbing* the object as ``{"level": 0..4, "rationale": "..."}``,
requested as structured output with that schema (``ANSWER_SCHEMA``). A text-only model
(``images=False``) gets the label and the scene context it can use instead of the crop. An
answer that is not that JSON, or whose level is out of range, is retried (the model is told
what was wrong) up to ``max_answer_attempts`` times and then raises VLMAnswerError naming the
object; a bad answer never silently becomes a default. HTTP 5xx/429 and timeouts
are retried ``http_retries`` times with exponential backoff, other HTTP errors are not.

The API key comes from the config or the environment (CASCO_VLM_API_KEY, else
OPENAI_API_KEY). It is sent only in the Authorization header: it is wrapped so that repr,
str and JSON serialization cannot show it, scrubbed from every logged or raised text, not
forwarded across redirects (they are refused), and never written to a file.
"""

from __future__ import annotations

import base64
import email.message
import hashlib
import http.client
import ipaddress
import json
import logging
import os
import re
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO, Any, NoReturn

import numpy as np

from casco_robot.errors import ConfigError
from casco_robot.scene import MovableObject, Scene
from risk.cache import AssessmentCache, CachedAssessment, fingerprint
from risk.errors import RiskError, VLMAnswerError, VLMConnectionError, VLMHTTPError, VLMTimeoutError
from risk.estimators import DEFAULT_LEVEL, default_assessment
from risk.labels import is_generic_label
from risk.levels import RiskLevel
from risk.report import ObjectAssessment, RiskReport

log = logging.getLogger(__name__)

ENV_BASE_URL = "CASCO_VLM_BASE_URL"
ENV_MODEL = "CASCO_VLM_MODEL"
ENV_API_KEY = "CASCO_VLM_API_KEY"
ENV_API_KEY_FALLBACK = "OPENAI_API_KEY"
ENV_TIMEOUT = "CASCO_VLM_TIMEOUT"
ENV_IMAGES = "CASCO_VLM_IMAGES"
ENV_SYSTEM_ROLE = "CASCO_VLM_SYSTEM_ROLE"

SYSTEM_PROMPT = """\
You assess household objects for a robot arm that may push, bump or knock over objects on a \
table or shelf while it moves. For the object shown, judge the CONSEQUENCE of the robot \
disturbing it, not its price alone:
- fragility: glass, ceramic, thin screens break; plastic, cardboard and cloth do not;
- contents: liquids or hot drinks spill, powders, soil or small parts scatter; judge from what \
you see (an empty plastic cup and a cup of hot coffee are the same category but not the same risk);
- value: expensive or irreplaceable items (electronics, documents, keepsakes);
- hazard: sharp, hot, burning, electrical or chemical objects, and damage to what is nearby.
Levels:
0 negligible - nothing happens (soft, light, unbreakable, empty; e.g. cardboard box, sponge).
1 low - minor and easily undone (sturdy, dry or sealed contents; e.g. plastic bottle, book).
2 medium - some mess or possible minor damage (e.g. ceramic mug, soda can, potted plant).
3 high - likely breakage, a liquid spill, or damage to a valuable item (e.g. wine glass, glass bottle, phone).
4 critical - severe, costly or dangerous (e.g. open laptop, kettle of hot water, lit candle, chemicals).
Answer with only a JSON object with two keys: "level", the integer 0 to 4, and "rationale", one short sentence of your own saying why."""

# Bump the version when the question changes; the hash makes an edit without a bump still
# invalidate cached answers.
PROMPT_VERSION = "casco-risk-prompt-2-" + hashlib.sha256(SYSTEM_PROMPT.encode()).hexdigest()[:12]

MAX_RATIONALE_CHARS = 400
_EXCERPT = 300

# The answer's schema, kept to the subset every structured-output server accepts in strict mode
# (all fields required, no extra fields, no length constraints): the level is an enum, so a
# constrained decoder cannot produce one out of range.
ANSWER_SCHEMA = {
    "type": "object",
    "properties": {
        "level": {"type": "integer", "enum": [0, 1, 2, 3, 4]},
        "rationale": {"type": "string"},
    },
    "required": ["level", "rationale"],
    "additionalProperties": False,
}
SCHEMA_NAME = "casco_risk_assessment"

# What the schema needs, a level and one short sentence, with headroom (the token counts: see
# docs/risk.md#vlm-estimator, "Answer length"). A model that rambles is cut here instead of at
# the timeout, and the cut answer is retried with a note that it was too long.
ANSWER_MAX_TOKENS = 96

# Structured-output forms, most specific first. A server that refuses one gets the next, for
# the rest of the session: OpenAI, vLLM, Ollama and llama.cpp's server take json_schema;
# llama-cpp-python's server takes a schema inside json_object; plain json_object only promises
# JSON; "none" sends no response_format at all.
RESPONSE_FORMATS = ("json_schema", "json_object_schema", "json_object", "none")

# Scene context for a text-only model: objects whose footprints are closer than this are "nearby".
NEARBY_M = 0.10

# A request's timeout is a deadline for all of it (connect, headers, body), at most an hour; an
# answer is a few hundred bytes, so a body beyond this is not an answer (a wrong endpoint, a runaway).
MAX_TIMEOUT_S = 3600.0
MAX_RESPONSE_BYTES = 4 * 1024 * 1024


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


def _is_loopback(host: str | None) -> bool:
    if not host:
        return False
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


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


class _BadAnswer(Exception):
    """An answer that does not follow the schema; the message says why (it is shown to the model)."""


def parse_answer(content: object) -> tuple[RiskLevel, str]:
    """Level and rationale from a model's message content; raises _BadAnswer saying what is wrong.

    Accepts the JSON object alone, inside a ``` code fence, or surrounded by prose.
    """
    if isinstance(content, list):  # some servers return content parts
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    if not isinstance(content, str) or not content.strip():
        raise _BadAnswer("the answer was empty")
    text = content.strip()
    fence = re.fullmatch(r"```[a-zA-Z]*\s*(.*?)\s*```", text, flags=re.S)
    if fence:
        text = fence.group(1)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        a, b = text.find("{"), text.rfind("}")
        try:
            obj = json.loads(text[a : b + 1]) if 0 <= a < b else None
        except json.JSONDecodeError:
            obj = None
        if obj is None:
            raise _BadAnswer("the answer was not a JSON object") from None
    if not isinstance(obj, dict):
        raise _BadAnswer(f"the answer was JSON {type(obj).__name__}, not an object")
    if "level" not in obj:
        raise _BadAnswer('the answer has no "level"')
    lv = obj["level"]
    if isinstance(lv, float) and lv.is_integer():
        lv = int(lv)
    if isinstance(lv, bool) or not isinstance(lv, int):
        raise _BadAnswer(f'"level" must be an integer 0..4, got {lv!r}')
    if not 0 <= lv <= 4:
        raise _BadAnswer(f'"level" {lv} is out of range; it must be an integer 0..4')
    rat = obj.get("rationale")
    if not isinstance(rat, str) or not rat.strip():
        raise _BadAnswer('"rationale" must be a non-empty string')
    rat = " ".join(rat.split())
    if re.fullmatch(r"<[^<>]*>", rat):  # a small model copying a template's placeholder, e.g. "<one short sentence>"
        raise _BadAnswer(f'"rationale" {rat!r} is a placeholder; write the reason for this object')
    if len(rat) > MAX_RATIONALE_CHARS:
        rat = rat[: MAX_RATIONALE_CHARS - 3] + "..."
    return RiskLevel(lv), rat


def encode_crop_png(crop: np.ndarray, max_side: int, object_name: str) -> str:
    """A data URL (``data:image/png;base64,...``) of an RGB uint8 crop, downscaled to ``max_side``."""
    import cv2

    img = np.asarray(crop)
    if (
        img.dtype != np.uint8
        or img.ndim not in (2, 3)
        or (img.ndim == 3 and img.shape[2] not in (3, 4))
        or min(img.shape[:2]) < 1
    ):
        raise RiskError(
            f"object '{object_name}': crop must be an H x W x 3 uint8 RGB image, got shape {img.shape} dtype {img.dtype}"
        )
    if img.ndim == 3:
        img = cv2.cvtColor(np.ascontiguousarray(img[..., :3]), cv2.COLOR_RGB2BGR)
    s = max(img.shape[:2])
    if s > max_side:
        f = max_side / s
        img = cv2.resize(
            img, (max(1, round(img.shape[1] * f)), max(1, round(img.shape[0] * f))), interpolation=cv2.INTER_AREA
        )
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RiskError(f"object '{object_name}': could not encode its crop as PNG")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    """Refuse redirects: urllib would forward the Authorization header to wherever they point."""

    def redirect_request(
        self,
        req: urllib.request.Request,
        fp: IO[bytes],
        code: int,
        msg: str,
        headers: email.message.Message,
        newurl: str,
    ) -> urllib.request.Request | None:
        return None


class _Deadline:
    """The end of one request: at ``seconds`` a timer shuts down the sockets the request opened, so a
    server that trickles bytes (each read well within the socket timeout) cannot hold it longer."""

    def __init__(self, seconds: float):
        import threading

        self.expired = False
        self._lock = threading.Lock()
        self._socks: list[socket.socket] = []
        self._timer = threading.Timer(seconds, self._expire)
        self._timer.daemon = True
        self._timer.start()

    def watch(self, sock: socket.socket) -> None:
        with self._lock:
            self._socks.append(sock)
            if self.expired:
                self._shut(sock)

    @staticmethod
    def _shut(sock: socket.socket) -> None:
        try:
            sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # already closed

    def _expire(self) -> None:
        with self._lock:
            self.expired = True
            for sock in self._socks:
                self._shut(sock)

    def cancel(self) -> None:
        self._timer.cancel()


def _watching(handler: type, current: list[_Deadline | None]) -> type:
    """``handler`` (urllib's HTTP or HTTPS handler) whose connections hand their socket to the current deadline."""

    class Watching(handler):
        def do_open(self, http_class: type, req: urllib.request.Request, **kw: object) -> http.client.HTTPResponse:
            class Watched(http_class):
                def connect(self) -> None:
                    super().connect()
                    deadline = current[0]
                    if deadline is not None and self.sock is not None:
                        deadline.watch(self.sock)

            return super().do_open(Watched, req, **kw)

    return Watching


class ChatClient:
    """Minimal chat-completions client (stdlib urllib). Knows retries, timeouts and redaction; not risk."""

    def __init__(self, config: VLMConfig) -> None:
        self.config = config
        self.response_format = config.response_format
        self.send_temperature = True
        self.finish_reason: str | None = None
        self.tokens_param = "max_tokens"
        self.requests = 0
        host = urllib.parse.urlsplit(config.url).hostname
        proxy = urllib.request.ProxyHandler({}) if _is_loopback(host) else urllib.request.ProxyHandler()
        self._deadline: list[_Deadline | None] = [None]
        self._opener = urllib.request.build_opener(
            proxy,
            _NoRedirect(),
            _watching(urllib.request.HTTPHandler, self._deadline),
            _watching(urllib.request.HTTPSHandler, self._deadline),
        )
        if config.api_key is not None and urllib.parse.urlsplit(config.url).scheme == "http" and not _is_loopback(host):
            log.warning(
                "VLM endpoint %s is plain http on a non-loopback host: the API key travels unencrypted", config.url
            )

    def redact(self, text: str) -> str:
        """``text`` with the API key (if any) replaced by ``***``."""
        k = self.config.api_key
        return text.replace(k.reveal(), "***") if k is not None else text

    def _headers(self) -> dict[str, str]:
        h = {"Content-Type": "application/json", "Accept": "application/json"}
        if self.config.api_key is not None:
            h["Authorization"] = "Bearer " + self.config.api_key.reveal()
        return h

    def response_format_body(self) -> dict | None:
        """The ``response_format`` the next request carries (None: the parameter is left out)."""
        if self.response_format == "json_schema":
            return {
                "type": "json_schema",
                "json_schema": {"name": SCHEMA_NAME, "strict": True, "schema": ANSWER_SCHEMA},
            }
        if self.response_format == "json_object_schema":
            return {"type": "json_object", "schema": ANSWER_SCHEMA}
        if self.response_format == "json_object":
            return {"type": "json_object"}
        return None

    def _body(self, messages: list) -> bytes:
        body = {"model": self.config.model, "messages": messages, self.tokens_param: self.config.max_tokens}
        if self.send_temperature:
            body["temperature"] = self.config.temperature
        fmt = self.response_format_body()
        if fmt is not None:
            body["response_format"] = fmt
        return json.dumps(body).encode("utf-8")

    def _step_format(self, to: str, status: int, detail: str, object_name: str) -> None:
        log.warning(
            "VLM endpoint refused response_format %s for '%s' (HTTP %d: %s); asking with %s from now on",
            self.response_format,
            object_name,
            status,
            detail,
            to,
        )
        self.response_format = to

    def _refuses_format(self, status: int, detail: str, object_name: str) -> bool:
        """Step down the structured-output forms if the error names the one sent; False if it does not."""
        if self.response_format == "none" or status < 400:
            return False
        text = detail.lower()
        if not any(w in text for w in ("response_format", "json_schema", "json_object", "schema")):
            return False
        nxt = RESPONSE_FORMATS[RESPONSE_FORMATS.index(self.response_format) + 1]
        self._step_format(nxt, status, detail, object_name)
        return True

    def _adapt(self, detail: str, object_name: str) -> bool:
        """After an HTTP 400 that did not name the response format: drop a parameter the server says it
        does not take, or else (once) the response format; False if there is nothing left to drop."""
        text = detail.lower()
        change = None
        if "max_tokens" in text and self.tokens_param == "max_tokens":
            self.tokens_param, change = "max_completion_tokens", "with max_completion_tokens"
        elif "temperature" in text and self.send_temperature:
            self.send_temperature, change = False, "without temperature"
        elif self.response_format != "none":
            self._step_format("none", 400, detail, object_name)
            return True
        if change:
            log.warning(
                "VLM endpoint rejected the request for '%s' with HTTP 400 (%s); retrying %s",
                object_name,
                detail,
                change,
            )
        return change is not None

    def _post(self, req: urllib.request.Request, object_name: str, attempts: int) -> bytes:
        """The response body of ``req`` within the deadline ``timeout_s`` (TimeoutError when it passes, however
        the server trickles its bytes); VLMHTTPError when the body exceeds MAX_RESPONSE_BYTES. An HTTPError
        is raised with its first 2000 body bytes already read, within the same deadline."""
        cfg = self.config
        deadline = self._deadline[0] = _Deadline(cfg.timeout_s)
        try:
            try:
                with self._opener.open(req, timeout=cfg.timeout_s) as resp:
                    length = resp.headers.get("Content-Length", "").strip()
                    announced = int(length) if length.isdigit() else 0
                    raw = resp.read(MAX_RESPONSE_BYTES + 1) if announced <= MAX_RESPONSE_BYTES else b""
                    if len(raw) < announced <= MAX_RESPONSE_BYTES:  # read(n) returns a cut body without a word
                        raise http.client.IncompleteRead(raw, announced - len(raw))
            except urllib.error.HTTPError as e:
                import io

                try:
                    detail = e.read(2000)
                except Exception:
                    detail = b""
                if deadline.expired:
                    raise TimeoutError("deadline") from None
                raise urllib.error.HTTPError(e.url, e.code, e.msg, e.headers, io.BytesIO(detail)) from None
            except (OSError, http.client.HTTPException):
                if deadline.expired:  # the timer cut the connection: that is the timeout, not a reset
                    raise TimeoutError("deadline") from None
                raise
            if deadline.expired:  # a close-delimited body cut at the deadline reads as a short body
                raise TimeoutError("deadline")
        finally:
            deadline.cancel()
            self._deadline[0] = None
        if len(raw) > MAX_RESPONSE_BYTES or announced > MAX_RESPONSE_BYTES:
            raise VLMHTTPError(
                object_name,
                f"the response from {cfg.url} is larger than {MAX_RESPONSE_BYTES // (1024 * 1024)} MB, which no answer "
                "is; is base_url a chat-completions endpoint?",
                None,
                attempts,
            )
        return raw

    def complete(self, messages: list, object_name: str) -> str:
        """The assistant message content for ``messages``; raises VLM*Error naming ``object_name``.
        ``finish_reason`` keeps the answer's (``length``: cut at ``max_tokens``).

        A response that is not chat-completions JSON raises _BadAnswer (the caller retries it
        like a malformed answer).
        """
        cfg = self.config
        self.finish_reason = None
        transient_left = cfg.http_retries
        backoff = cfg.retry_backoff_s
        attempts = 0
        while True:
            attempts += 1
            self.requests += 1
            log.debug(
                "VLM request %d for object '%s': POST %s model=%s response_format=%s",
                attempts,
                object_name,
                cfg.url,
                cfg.model,
                self.response_format,
            )
            req = urllib.request.Request(cfg.url, data=self._body(messages), headers=self._headers(), method="POST")
            problem: str | None = None
            status: int | None = None
            kind = "http"
            wait = backoff
            try:
                raw = self._post(req, object_name, attempts)
                break
            except urllib.error.HTTPError as e:
                status = e.code
                try:
                    detail = e.read(2000).decode("utf-8", "replace")
                except Exception:
                    detail = ""
                detail = self.redact(" ".join(detail.split()))[:_EXCERPT]
                if 300 <= e.code < 400:
                    raise VLMConnectionError(
                        object_name,
                        f"endpoint redirected (HTTP {e.code}) to {self.redact(e.headers.get('Location', '?'))}; redirects are refused, set base_url to the final address",
                        e.code,
                        attempts,
                    ) from None
                if self._refuses_format(e.code, detail, object_name):
                    continue
                if e.code == 400 and self._adapt(detail, object_name):
                    continue
                problem = (
                    f"HTTP {e.code} {self.redact(str(e.reason))}: {detail}"
                    if detail
                    else f"HTTP {e.code} {self.redact(str(e.reason))}"
                )
                retry_after = (e.headers.get("Retry-After") or "").strip() if e.headers else ""
                if retry_after.isdigit():  # the server knows best when it will take requests again
                    wait = max(backoff, min(float(retry_after), 60.0))
                if not (e.code >= 500 or e.code == 429):
                    raise VLMHTTPError(object_name, f"{problem} from {cfg.url}", e.code, attempts) from None
            except TimeoutError as e:
                kind, problem = "timeout", f"no answer within {cfg.timeout_s:g} s ({type(e).__name__})"
            except urllib.error.URLError as e:
                if isinstance(e.reason, (TimeoutError, socket.timeout)):
                    kind, problem = "timeout", f"no answer within {cfg.timeout_s:g} s (connect)"
                else:
                    raise VLMConnectionError(
                        object_name, f"cannot reach {cfg.url}: {self.redact(str(e.reason))}", None, attempts
                    ) from None
            except (ConnectionError, OSError, http.client.HTTPException) as e:  # reset or cut off mid-answer: transient
                kind, problem = "connection", f"connection failed: {type(e).__name__} {self.redact(str(e))}".rstrip()
            retryable = kind != "timeout" or cfg.retry_on_timeout
            if retryable and transient_left > 0:
                transient_left -= 1
                log.warning("VLM request for object '%s' failed (%s); retrying in %.2g s", object_name, problem, wait)
                time.sleep(wait)
                backoff *= 2
                continue
            msg = f"{problem} from {cfg.url} after {attempts} attempt(s)"
            if kind == "timeout":
                raise VLMTimeoutError(object_name, msg, None, attempts) from None
            if kind == "connection":
                raise VLMConnectionError(object_name, msg, None, attempts) from None
            raise VLMHTTPError(object_name, msg, status, attempts) from None
        try:
            doc = json.loads(raw.decode("utf-8"))
            choice = doc["choices"][0]
            content = choice["message"]["content"]
            self.finish_reason = choice.get("finish_reason")
        except (UnicodeDecodeError, json.JSONDecodeError, KeyError, IndexError, TypeError):
            raise _BadAnswer("the server response was not chat-completions JSON") from None
        log.debug("VLM answer for object '%s': %s", object_name, self.redact(str(content))[:_EXCERPT])
        return content


def _world_points(obj: MovableObject) -> np.ndarray:
    T = obj.pose.matrix()
    return obj.local_vertices() @ T[:3, :3].T + T[:3, 3]


def scene_context(obj: MovableObject, scene: Scene | None) -> str:
    """What a text-only model can use instead of the crop: the object's size, mass, how high it stands
    (above the robot's base, i.e. the surface the arm is mounted on), and the labels of the objects
    next to it (what a cascade would reach first)."""
    pts = _world_points(obj)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    w, d, h = ((hi - lo) * 100).round().astype(int)
    text = f"Size {w} x {d} x {h} cm, mass {obj.mass * 1000:.0f} g"
    if scene is None:
        return text + "."
    text += f", its base {lo[2] - scene.robot_base.position[2]:+.2f} m above the robot's base."
    near = []
    for o in scene.objects:
        if o is obj or o.name == obj.name:
            continue
        q = _world_points(o)
        gap = np.maximum(0.0, np.maximum(q.min(axis=0)[:2] - hi[:2], lo[:2] - q.max(axis=0)[:2]))
        if float(np.hypot(*gap)) < NEARBY_M:
            near.append(o.label if not is_generic_label(o.label) else "an unidentified object")
    text += (
        f" Next to it (within {NEARBY_M * 100:.0f} cm): {', '.join(near)}."
        if near
        else " Nothing else stands next to it."
    )
    return text


@dataclass
class VLMEstimator:
    """Risk levels from a VLM, one chat-completions request per object (cached by fingerprint).

    Fields: ``config`` (VLMConfig), ``cache`` (an AssessmentCache shared across scenes of a
    session; load one from a file to reproduce an episode offline), ``default_level`` for
    objects with neither a crop nor a meaningful label (reported as fallbacks).
    """

    config: VLMConfig
    cache: AssessmentCache = field(default_factory=AssessmentCache)
    default_level: RiskLevel = DEFAULT_LEVEL
    name: str = field(default="vlm", init=False)

    def __post_init__(self) -> None:
        self.default_level = RiskLevel.parse(self.default_level)
        self.client = ChatClient(self.config)
        self.cache_hits = 0

    @property
    def requests(self) -> int:
        """HTTP requests made so far (cache hits make none)."""
        return self.client.requests

    def messages(self, obj: MovableObject, scene: Scene | None = None) -> list:
        """The chat messages asked about ``obj`` (system prompt, then label hint and crop, or for a
        text-only model the label and ``scene_context``)."""
        generic = is_generic_label(obj.label)
        ask = "What is the consequence of the robot disturbing this object? Answer with the JSON object only."
        if not self.config.images:
            text = f"This model receives no image. Label from the perception system: '{obj.label}'. {scene_context(obj, scene)} {ask}"
            if not self.config.system_role:
                return [{"role": "user", "content": f"{SYSTEM_PROMPT}\n\n{text}"}]
            return [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": text}]
        hint = (
            "No label is known; judge from the image."
            if generic
            else f"Label hint from the perception system: '{obj.label}' (it may be wrong or too generic; trust the image)."
        )
        if obj.crop is None:
            hint += " No image is available; judge from the label."
        parts: list = [{"type": "text", "text": f"{hint} {ask}"}]
        if obj.crop is not None:
            parts.append(
                {
                    "type": "image_url",
                    "image_url": {"url": encode_crop_png(obj.crop, self.config.max_image_side, obj.name)},
                }
            )
        if not self.config.system_role:
            return [{"role": "user", "content": [{"type": "text", "text": SYSTEM_PROMPT}, *parts]}]
        return [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": parts}]

    def assess_object(self, obj: MovableObject, scene: Scene | None = None) -> ObjectAssessment:
        """One object's assessment: from the cache, from the model, or the default if there is nothing to show it."""
        if is_generic_label(obj.label) and (obj.crop is None or not self.config.images):
            why = (
                "no crop and no semantic label to show the VLM"
                if self.config.images
                else "no semantic label to tell a text-only model"
            )
            return default_assessment(obj.name, obj.label, self.default_level, why)
        messages = self.messages(obj, scene)
        if self.config.images:
            key = fingerprint(obj.label, obj.crop, self.config.model, PROMPT_VERSION)
        else:  # the question is the text: label and scene context
            key = fingerprint(messages[-1]["content"], None, self.config.model, PROMPT_VERSION)
        hit = self.cache.get(key)
        if hit is not None:
            self.cache_hits += 1
            log.debug("VLM cache hit for object '%s' (%s)", obj.name, key[:12])
            return ObjectAssessment(obj.name, hit.level, hit.rationale, "vlm", cached=True)
        before = self.client.requests
        last = ""
        for attempt in range(1, self.config.max_answer_attempts + 1):
            content = None
            try:
                content = self.client.complete(messages, obj.name)
                level, rationale = parse_answer(content)
            except _BadAnswer as bad:
                why = str(bad)
                if self.client.finish_reason == "length":
                    why += f" (it was cut off at the {self.config.max_tokens}-token limit; keep the rationale to one short sentence)"
                last = (
                    f"{why}; answer was {self.client.redact(str(content))[:_EXCERPT]!r}" if content is not None else why
                )
                log.warning("VLM answer %d for object '%s' rejected: %s", attempt, obj.name, last)
                if content is not None:
                    messages = messages + [
                        {"role": "assistant", "content": content if isinstance(content, str) else json.dumps(content)},
                        {
                            "role": "user",
                            "content": f'That answer was invalid: {why}. Reply with only the JSON object: "level" (integer 0 to 4) and "rationale" (one short sentence saying why).',
                        },
                    ]
                continue
            self.cache.put(key, CachedAssessment(level, rationale, self.config.model, obj.label, obj.name))
            return ObjectAssessment(obj.name, level, rationale, "vlm")
        n = self.client.requests - before
        raise VLMAnswerError(
            obj.name, f"no valid answer after {self.config.max_answer_attempts} attempt(s): {last}", None, n
        )

    def assess(self, scene: Scene) -> RiskReport:
        hits0, req0 = self.cache_hits, self.client.requests
        out = tuple(self.assess_object(o, scene) for o in scene.objects)
        info = {
            "model": self.config.model,
            "base_url": self.config.base_url,
            "prompt_version": PROMPT_VERSION,
            "requests": self.client.requests - req0,
            "cache_hits": self.cache_hits - hits0,
            "default_level": int(self.default_level),
            "response_format": self.client.response_format,
            "images": self.config.images,
        }
        return RiskReport(self.name, out, info)
