"""The chat-completions transport of the VLM risk estimator: one stdlib-urllib client that knows
retries with backoff, a deadline for the whole request, redaction of the API key, refused
redirects, and stepping down the structured-output forms a server refuses; nothing of risk but
the answer's schema it asks for (:mod:`risk.vlm_answer`).
"""

from __future__ import annotations

import email.message
import http.client
import ipaddress
import json
import logging
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from typing import IO, TYPE_CHECKING

from risk.errors import VLMConnectionError, VLMHTTPError, VLMTimeoutError
from risk.vlm_answer import _EXCERPT, ANSWER_SCHEMA, RESPONSE_FORMATS, SCHEMA_NAME, _BadAnswer

if TYPE_CHECKING:
    from risk.vlm_config import VLMConfig

log = logging.getLogger("risk.vlm")  # the estimator's logger: one name to turn the VLM's logging up or down

# An answer is a few hundred bytes, so a body beyond this is not an answer (a wrong endpoint, a runaway).
MAX_RESPONSE_BYTES = 4 * 1024 * 1024


def _is_loopback(host: str | None) -> bool:
    if not host:
        return False
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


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
