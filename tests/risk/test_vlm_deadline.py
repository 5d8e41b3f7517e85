"""The VLM request is bounded as a whole (issue 31): a deadline for connect, headers and body however
slowly a server trickles its bytes, a capped body, and a timeout that is a number of seconds a socket
can wait. Each server here is a loopback socket in a thread that serves a bounded script and stops."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from casco_app.cli import main
from casco_robot.errors import ConfigError
from casco_robot.scenarios import tabletop_instance
from casco_robot.scene_file import save_scene
from risk import VLMConfig, VLMHTTPError, VLMTimeoutError
from risk.vlm import ChatClient

MAX_RESPONSE_BYTES = 4 * 1024 * 1024  # the cap the client states

ANSWER = json.dumps(
    {"choices": [{"message": {"role": "assistant", "content": '{"level": 1, "rationale": "ok"}'}}]}
).encode()


class TrickleServer:
    """Answers every connection with ``head`` (sent at once), then ``body`` one chunk every ``every`` s,
    for at most ``for_s`` s per connection; then closes. Stops accepting after ``life_s``."""

    def __init__(self, head: bytes, body: bytes, every: float, chunk: int = 1, for_s: float = 8.0):
        self.head, self.body, self.every, self.chunk, self.for_s = head, body, every, chunk, for_s
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.connections = 0
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def _serve(self) -> None:
        t_end = time.monotonic() + 30.0
        while not self.stop.is_set() and time.monotonic() < t_end:
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            self.connections += 1
            threading.Thread(target=self._answer, args=(conn,), daemon=True).start()

    def _answer(self, conn: socket.socket) -> None:
        with conn:
            conn.settimeout(2.0)
            data = b""
            try:
                while b"\r\n\r\n" not in data:
                    data += conn.recv(65536)
                head, rest = data.split(b"\r\n\r\n", 1)
                length = next(
                    int(ln.split(b":")[1]) for ln in head.split(b"\r\n") if ln.lower().startswith(b"content-length")
                )
                while len(rest) < length:
                    rest += conn.recv(65536)
                conn.sendall(self.head)
                t0 = time.monotonic()
                for k in range(0, len(self.body), self.chunk):
                    if self.stop.is_set() or time.monotonic() - t0 > self.for_s:
                        return
                    conn.sendall(self.body[k : k + self.chunk])
                    if self.every:
                        time.sleep(self.every)
            except OSError:
                return  # the client hung up

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.sock.close()


@pytest.fixture
def serve():
    servers: list[TrickleServer] = []

    def start(*a, **k) -> TrickleServer:
        servers.append(TrickleServer(*a, **k))
        return servers[-1]

    yield start
    for s in servers:
        s.close()


def _client(server: TrickleServer, timeout_s: float) -> ChatClient:
    return ChatClient(VLMConfig(base_url=server.base_url, model="m", timeout_s=timeout_s, http_retries=0))


def _ask(client: ChatClient) -> tuple[type[BaseException] | None, str, float]:
    t0 = time.monotonic()
    try:
        client.complete([{"role": "user", "content": "rate this"}], "mug_1")
        return None, "", time.monotonic() - t0
    except Exception as e:
        return type(e), str(e), time.monotonic() - t0


def test_a_body_trickled_one_byte_at_a_time_ends_at_the_deadline(serve):
    head = b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: %d\r\n\r\n" % len(ANSWER)
    s = serve(head, ANSWER, every=0.3)  # each byte well within the socket timeout
    kind, msg, seconds = _ask(_client(s, timeout_s=1.0))
    assert kind is VLMTimeoutError and "'mug_1'" in msg and "within 1 s" in msg, (kind, msg)
    assert seconds < 2.5, seconds


def test_headers_trickled_one_byte_at_a_time_end_at_the_deadline(serve):
    head = b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: %d\r\n\r\n" % len(ANSWER)
    s = serve(b"", head + ANSWER, every=0.3)
    kind, msg, seconds = _ask(_client(s, timeout_s=1.0))
    assert kind is VLMTimeoutError and seconds < 2.5, (kind, msg, seconds)


def test_a_close_delimited_body_cut_at_the_deadline_is_a_timeout_not_a_bad_answer(serve):
    s = serve(b"HTTP/1.0 200 OK\r\nContent-Type: application/json\r\n\r\n", ANSWER, every=0.3)
    kind, msg, seconds = _ask(_client(s, timeout_s=1.0))
    assert kind is VLMTimeoutError and seconds < 2.5, (kind, msg, seconds)


def test_a_prompt_answer_is_read_whole(serve):
    head = b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: %d\r\n\r\n" % len(ANSWER)
    s = serve(head, ANSWER, every=0.0, chunk=len(ANSWER))
    client = _client(s, timeout_s=5.0)
    assert client.complete([{"role": "user", "content": "x"}], "mug_1") == '{"level": 1, "rationale": "ok"}'


@pytest.mark.parametrize("announced", [True, False])
def test_a_body_beyond_the_cap_is_refused_with_a_clear_error(serve, announced):
    body = b"[" + b"0," * (MAX_RESPONSE_BYTES // 2 + 10) + b"0]"
    length = b"Content-Length: %d\r\n" % len(body) if announced else b""
    s = serve(b"HTTP/1.0 200 OK\r\nContent-Type: application/json\r\n" + length + b"\r\n", body, 0.0, 65536)
    kind, msg, seconds = _ask(_client(s, timeout_s=20.0))
    assert kind is VLMHTTPError and "larger than 4 MB" in msg and "'mug_1'" in msg, (kind, msg[:300])
    assert s.connections == 1  # not retried: it is no transient failure


@pytest.mark.parametrize("value", ["inf", "1e12", "nan", "-1", "0"])
def test_an_infinite_or_absurd_timeout_from_the_environment_is_refused_naming_it(value):
    env = {"CASCO_VLM_BASE_URL": "http://127.0.0.1:9/v1", "CASCO_VLM_MODEL": "m", "CASCO_VLM_TIMEOUT": value}
    with pytest.raises(ConfigError, match="CASCO_VLM_TIMEOUT must be a finite number of seconds"):
        VLMConfig.from_env(env)


@pytest.mark.parametrize("value", [float("inf"), 1e12])
def test_an_infinite_or_absurd_timeout_in_code_is_refused(value):
    with pytest.raises(ConfigError, match="finite number of seconds"):
        VLMConfig(base_url="http://127.0.0.1:9/v1", model="m", timeout_s=value)


def test_risk_with_a_huge_timeout_flag_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    scene = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
    monkeypatch.setenv("CASCO_VLM_BASE_URL", "http://127.0.0.1:9/v1")
    monkeypatch.setenv("CASCO_VLM_MODEL", "m")
    assert main(["risk", str(scene), "--estimator", "vlm", "--vlm-timeout", "1e12"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vlm-timeout" in err[0] and "1e+12" in err[0], err
