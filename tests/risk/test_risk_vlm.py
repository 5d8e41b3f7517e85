"""The VLM estimator against a real chat-completions server on loopback with scripted answers.

Every test checks the outcome and that the API key reached the server in the Authorization
header but never appears in logs (captured at DEBUG) nor in exception text.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape
from risk import (
    AssessmentCache,
    RiskCacheError,
    RiskLevel,
    VLMAnswerError,
    VLMConfig,
    VLMConnectionError,
    VLMEstimator,
    VLMHTTPError,
    VLMTimeoutError,
    apply_report,
)
from risk.vlm import ANSWER_MAX_TOKENS, ANSWER_SCHEMA, RESPONSE_FORMATS, _BadAnswer, parse_answer, scene_context

KEY = "sk-test-S3CRET-0123456789abcdef"


def answer(level, rationale="because") -> dict:
    return {"content": json.dumps({"level": level, "rationale": rationale})}


class ScriptedVLM:
    """A chat-completions server; each request consumes the next script step (the last one repeats).

    Steps: {"content": str} answers with that message content; {"status": int, "body": str}
    answers with an HTTP error; {"sleep": s, ...} waits first; {"raw": bytes} sends a raw body;
    {"echo_auth": True} puts the received Authorization header into an error body;
    {"finish_reason": "length"} marks an answer cut at max_tokens.
    """

    def __init__(self, script):
        self.script = list(script)
        self.requests: list[dict] = []
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                owner.requests.append({"path": self.path, "headers": dict(self.headers), "body": json.loads(body)})
                step = owner.script[min(len(owner.requests), len(owner.script)) - 1]
                try:
                    if "sleep" in step:
                        time.sleep(step["sleep"])
                    if "status" in step:
                        text = step.get("body", "error")
                        if step.get("echo_auth"):
                            text += " received " + self.headers.get("Authorization", "")
                        data = text.encode()
                        self.send_response(step["status"])
                        for k, v in step.get("headers", {}).items():
                            self.send_header(k, v)
                    else:
                        data = (
                            step["raw"]
                            if "raw" in step
                            else json.dumps(
                                {
                                    "id": "x",
                                    "object": "chat.completion",
                                    "choices": [
                                        {
                                            "index": 0,
                                            "message": {"role": "assistant", "content": step["content"]},
                                            "finish_reason": step.get("finish_reason", "stop"),
                                        }
                                    ],
                                }
                            ).encode()
                        )
                        self.send_response(200)
                        self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(step.get("length", len(data))))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (timeout test)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
        self.thread.start()
        self.base_url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def vlm():
    servers = []

    def start(*script):
        s = ScriptedVLM(script)
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.close()


@pytest.fixture
def logs(caplog):
    caplog.set_level(logging.DEBUG)
    return caplog


def crop(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (12, 10, 3), dtype=np.uint8)


def make_scene(specs) -> Scene:
    """specs: (name, label, crop or None)."""
    objs = [
        MovableObject(n, lbl, [Shape.box((0.03, 0.03, 0.05))], Pose.of((0.4 + 0.1 * i, 0.0, 0.05)), 0.2, crop=c)
        for i, (n, lbl, c) in enumerate(specs)
    ]
    return Scene("vlm-test", [], objs, (0.0,) * 7, Goal.joints([0.0] * 7))


def config(server, **kw) -> VLMConfig:
    kw.setdefault("retry_backoff_s", 0.0)
    return VLMConfig(base_url=server.base_url, model="test-vlm", api_key=KEY, **kw)


def assert_key_safe(server, logs, *texts):
    assert server.requests, "the server saw no request"
    assert all(r["headers"].get("Authorization") == f"Bearer {KEY}" for r in server.requests)
    assert "VLM request" in logs.text  # debug logging was on and captured
    assert KEY not in logs.text
    for t in texts:
        assert KEY not in t


def test_good_answer_sends_crop_label_and_schema_request(vlm, logs):
    s = vlm(answer(3, "Thin glass that shatters if pushed over."))
    c = crop(1)
    est = VLMEstimator(config(s))
    rep = est.assess(make_scene([("glass_1", "wine glass", c)]))
    a = rep["glass_1"]
    assert (a.level, a.source, a.rationale) == (RiskLevel.HIGH, "vlm", "Thin glass that shatters if pushed over.")
    assert len(s.requests) == 1 and rep.info["requests"] == 1
    req = s.requests[0]
    assert req["path"] == "/v1/chat/completions"
    body = req["body"]
    assert body["model"] == "test-vlm" and body["temperature"] == 0 and body["max_tokens"] == ANSWER_MAX_TOKENS
    assert body["response_format"] == {
        "type": "json_schema",
        "json_schema": {"name": "casco_risk_assessment", "strict": True, "schema": ANSWER_SCHEMA},
    }
    assert rep.info["response_format"] == "json_schema" and rep.info["images"] is True
    system, user = body["messages"]
    assert system["role"] == "system" and "CONSEQUENCE" in system["content"] and '"level"' in system["content"]
    text = next(p for p in user["content"] if p["type"] == "text")["text"]
    assert "'wine glass'" in text
    url = next(p for p in user["content"] if p["type"] == "image_url")["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    png = np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8)
    assert np.array_equal(cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB), c)  # the crop, lossless
    assert_key_safe(s, logs, repr(est.config), str(est.config), repr(rep))


def test_malformed_json_then_good_answer_is_retried(vlm, logs):
    s = vlm(
        {"content": "{level: 3, this is not json"},
        {"content": '```json\n{"level": 1, "rationale": "Sturdy plastic."}\n```'},
    )
    rep = VLMEstimator(config(s)).assess(make_scene([("bottle", "plastic bottle", crop(2))]))
    assert rep["bottle"].level == RiskLevel.LOW and rep["bottle"].rationale == "Sturdy plastic."
    assert len(s.requests) == 2
    retry = s.requests[1]["body"]["messages"]
    assert retry[2] == {"role": "assistant", "content": "{level: 3, this is not json"}  # the model sees its bad answer
    assert "not a JSON object" in retry[3]["content"]
    assert_key_safe(s, logs)


def test_out_of_range_level_errors_after_bounded_retries_naming_the_object(vlm, logs):
    s = vlm(answer(7))
    est = VLMEstimator(config(s, max_answer_attempts=3))
    with pytest.raises(VLMAnswerError) as ei:
        est.assess(make_scene([("mug_3", "mug", crop(3))]))
    msg = str(ei.value)
    assert "'mug_3'" in msg and "out of range" in msg and "3 attempt" in msg
    assert ei.value.object_name == "mug_3" and ei.value.attempts == 3
    assert len(s.requests) == 3
    assert len(est.cache) == 0  # nothing invalid is cached
    assert_key_safe(s, logs, msg)


def test_slow_answer_times_out_with_error_naming_the_object(vlm, logs):
    s = vlm({"sleep": 1.5, **answer(2)})
    est = VLMEstimator(config(s, timeout_s=0.25, http_retries=1))
    with pytest.raises(VLMTimeoutError) as ei:
        est.assess(make_scene([("bowl", "bowl", crop(4))]))
    msg = str(ei.value)
    assert "'bowl'" in msg and "0.25 s" in msg and "2 attempt" in msg
    assert len(s.requests) == 2  # one retry, then the error
    assert_key_safe(s, logs, msg)


def test_http_500_errors_after_retries_with_status_and_never_echoes_the_key(vlm, logs):
    s = vlm({"status": 500, "body": "upstream exploded;", "echo_auth": True})
    est = VLMEstimator(config(s, http_retries=2))
    with pytest.raises(VLMHTTPError) as ei:
        est.assess(make_scene([("laptop", "laptop", crop(5))]))
    msg = str(ei.value)
    assert "'laptop'" in msg and "HTTP 500" in msg and "upstream exploded" in msg and "3 attempt" in msg
    assert ei.value.status == 500
    assert "***" in msg  # the echoed key was scrubbed, not dropped silently
    assert len(s.requests) == 3
    assert_key_safe(s, logs, msg)


def test_transient_failures_then_good_answer_recovers(vlm, logs):
    s = vlm(
        {"status": 503, "body": "busy"},
        {"status": 429, "body": "slow down", "headers": {"Retry-After": "0"}},
        {"raw": b'{"choi', "length": 200},  # connection cut mid-answer
        answer(4, "Expensive electronics."),
    )
    rep = VLMEstimator(config(s, http_retries=3)).assess(make_scene([("laptop", "laptop", crop(5))]))
    assert rep["laptop"].level == RiskLevel.CRITICAL and len(s.requests) == 4
    assert logs.text.count("retrying in") == 3
    assert_key_safe(s, logs)


def test_http_401_is_not_retried(vlm, logs):
    s = vlm({"status": 401, "body": "bad key", "echo_auth": True})
    with pytest.raises(VLMHTTPError) as ei:
        VLMEstimator(config(s, http_retries=3)).assess(make_scene([("cup", "cup", crop(6))]))
    assert ei.value.status == 401 and "'cup'" in str(ei.value) and len(s.requests) == 1
    assert_key_safe(s, logs, str(ei.value))


def test_redirects_are_refused_so_the_key_is_not_forwarded(vlm, logs):
    s = vlm({"status": 307, "body": "", "headers": {"Location": "/elsewhere/chat/completions"}})
    with pytest.raises(VLMConnectionError, match="redirect"):
        VLMEstimator(config(s)).assess(make_scene([("cup", "cup", crop(6))]))
    assert [r["path"] for r in s.requests] == ["/v1/chat/completions"]
    assert_key_safe(s, logs)


def formats(server) -> list:
    """The response_format each request carried (None: left out)."""
    return [r["body"].get("response_format") for r in server.requests]


PLAIN_SCHEMA = {"type": "json_object", "schema": ANSWER_SCHEMA}


def test_llama_cpp_python_refusing_json_schema_gets_json_object_with_schema_for_the_session(vlm, logs):
    # what llama-cpp-python 0.3's server answers to the OpenAI json_schema form: HTTP 500, not 400
    refusal = {
        "status": 500,
        "body": "{\"error\": {\"message\": \"[{'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), 'msg': \"Input should be 'text' or 'json_object'\"}]\"}}",
    }
    s = vlm(refusal, answer(0, "Soft."))
    est = VLMEstimator(config(s, http_retries=0))  # a refusal is not a transient failure: no retry budget used
    rep = est.assess(make_scene([("sponge", "sponge", crop(7)), ("towel", "towel", crop(8))]))
    assert rep.levels() == {"sponge": RiskLevel.NEGLIGIBLE, "towel": RiskLevel.NEGLIGIBLE}
    assert formats(s)[0]["type"] == "json_schema"
    assert formats(s)[1:] == [PLAIN_SCHEMA, PLAIN_SCHEMA]  # remembered for the session
    assert rep.info["response_format"] == "json_object_schema" and "refused response_format json_schema" in logs.text
    assert_key_safe(s, logs)


def test_server_refusing_a_schema_inside_json_object_gets_plain_json_object(vlm, logs):
    s = vlm(
        {"status": 400, "body": "response_format.type 'json_schema' is not supported"},
        {"status": 422, "body": "response_format: extra field 'schema' not permitted"},
        answer(1, "Sturdy plastic."),
    )
    est = VLMEstimator(config(s))
    rep = est.assess(make_scene([("bottle", "plastic bottle", crop(2)), ("cup", "plastic cup", crop(3))]))
    assert rep["bottle"].level == RiskLevel.LOW and rep["cup"].level == RiskLevel.LOW
    assert [f["type"] for f in formats(s)[:2]] == ["json_schema", "json_object"] and "schema" in formats(s)[1]
    assert formats(s)[2:] == [{"type": "json_object"}] * 2
    assert est.client.response_format == "json_object"
    assert_key_safe(s, logs)


def test_server_without_json_mode_gets_the_request_again_without_response_format(vlm, logs):
    s = vlm({"status": 400, "body": "unknown field response_format"}, answer(0, "Soft."))
    est = VLMEstimator(config(s, response_format="json_object"))
    rep = est.assess(make_scene([("sponge", "sponge", crop(7)), ("towel", "towel", crop(8))]))
    assert rep["sponge"].level == RiskLevel.NEGLIGIBLE
    assert formats(s) == [{"type": "json_object"}, None, None]  # remembered for the session
    assert rep.info["response_format"] == "none"
    assert_key_safe(s, logs)


def test_the_whole_response_format_chain_then_an_error_when_nothing_is_left(vlm, logs):
    s = vlm(
        {"status": 400, "body": "json_schema: unknown type"},
        {"status": 400, "body": "schema is not a field of response_format"},
        {"status": 400, "body": "json_object: unsupported response_format"},
        {"status": 400, "body": "response_format: what is that"},
    )
    with pytest.raises(VLMHTTPError, match="'vase'.*HTTP 400.*what is that"):
        VLMEstimator(config(s)).assess(make_scene([("vase", "vase", crop(40))]))
    assert [None if f is None else (f["type"], "schema" in f or "json_schema" in f) for f in formats(s)] == [
        ("json_schema", True),
        ("json_object", True),
        ("json_object", False),
        None,
    ]
    assert RESPONSE_FORMATS == ("json_schema", "json_object_schema", "json_object", "none")
    assert_key_safe(s, logs)


def test_a_500_that_does_not_name_the_format_is_retried_not_stepped_down(vlm, logs):
    s = vlm({"status": 500, "body": "out of memory"}, answer(2, "Ceramic."))
    rep = VLMEstimator(config(s, http_retries=1)).assess(make_scene([("bowl", "bowl", crop(41))]))
    assert rep["bowl"].level == RiskLevel.MEDIUM
    assert [f["type"] for f in formats(s)] == ["json_schema", "json_schema"]
    assert_key_safe(s, logs)


def test_answer_cut_at_max_tokens_is_retried_with_a_note_that_it_was_too_long(vlm, logs):
    s = vlm(
        {"content": '{"level": 3, "rationale": "A wine glass is made of thin', "finish_reason": "length"},
        answer(3, "Thin glass."),
    )
    rep = VLMEstimator(config(s, max_tokens=12)).assess(make_scene([("glass", "wine glass", crop(42))]))
    assert rep["glass"].level == RiskLevel.HIGH and rep["glass"].rationale == "Thin glass."
    assert [r["body"]["max_tokens"] for r in s.requests] == [12, 12]
    note = s.requests[1]["body"]["messages"][-1]["content"]
    assert "cut off at the 12-token limit" in note
    assert_key_safe(s, logs)


def test_text_only_model_gets_label_and_scene_context_instead_of_the_crop(vlm, logs):
    s = vlm(answer(3, "Glass next to a laptop."), answer(4, "Expensive."), answer(3, "Glass, alone."))
    scene = make_scene(
        [("glass", "wine glass", crop(50)), ("laptop", "laptop", crop(51)), ("seg_9", "unknown", crop(52))]
    )
    # make_scene spaces objects 10 cm apart (6 cm wide): glass and laptop are 4 cm apart, seg_9 beyond the laptop
    est = VLMEstimator(config(s, images=False))
    rep = est.assess(scene)
    assert [a.source for a in rep.assessments] == [
        "vlm",
        "vlm",
        "default",
    ]  # an unlabelled crop tells a text model nothing
    assert len(s.requests) == 2 and rep.info["images"] is False
    text = s.requests[0]["body"]["messages"][1]["content"]
    assert isinstance(text, str) and "image_url" not in json.dumps(s.requests[0]["body"])
    assert "'wine glass'" in text and "no image" in text
    assert "Size 6 x 6 x 10 cm, mass 200 g" in text and "Next to it (within 10 cm): laptop." in text
    assert "wine glass, an unidentified object" in s.requests[1]["body"]["messages"][1]["content"]
    # the cache key is the question: the same glass without its neighbour is asked again
    alone = make_scene([("glass", "wine glass", crop(50))])
    assert est.assess(alone)["glass"].rationale == "Glass, alone." and len(s.requests) == 3
    assert "Nothing else stands next to it." in s.requests[2]["body"]["messages"][1]["content"]
    assert est.assess(alone)["glass"].cached and len(s.requests) == 3
    assert_key_safe(s, logs)


def test_scene_context_says_how_high_the_object_stands():
    obj = MovableObject("cup", "mug", [Shape.cylinder(0.04, 0.05)], Pose.of((0.5, 0.0, 0.80)), 0.3)
    assert scene_context(obj, None) == "Size 8 x 8 x 10 cm, mass 300 g."
    shelf = Scene("s", [], [obj], (0.0,) * 7, Goal.joints([0.0] * 7), robot_base=Pose.of((0.0, 0.0, 0.25)))
    assert (
        scene_context(obj, shelf)
        == "Size 8 x 8 x 10 cm, mass 300 g, its base +0.50 m above the robot's base. Nothing else stands next to it."
    )


def test_http_400_naming_parameters_adapts_the_request_then_fails_when_nothing_is_left(vlm, logs):
    s = vlm(
        {"status": 400, "body": "Unsupported parameter: 'max_tokens'; use 'max_completion_tokens'"},
        {"status": 400, "body": "temperature: only the default (1) is supported"},
        answer(2, "Ceramic."),
    )
    rep = VLMEstimator(config(s)).assess(make_scene([("bowl", "bowl", crop(14))]))
    assert rep["bowl"].level == RiskLevel.MEDIUM
    b = [r["body"] for r in s.requests]
    assert "max_tokens" in b[0] and "max_completion_tokens" in b[1] and "max_tokens" not in b[1]
    assert "temperature" in b[1] and "temperature" not in b[2] and b[2]["response_format"]["type"] == "json_schema"
    s2 = vlm({"status": 400, "body": "image input is not supported by this model"})
    with pytest.raises(VLMHTTPError, match="'bowl'.*HTTP 400.*image input is not supported"):
        VLMEstimator(config(s2)).assess(make_scene([("bowl", "bowl", crop(14))]))
    assert len(s2.requests) == 2 and formats(s2)[1] is None  # response_format dropped once, then the error
    assert_key_safe(s, logs)


def test_connection_refused_names_the_object(vlm, logs):
    s = vlm(answer(1))
    url = s.base_url
    s.close()
    cfg = VLMConfig(base_url=url, model="m", api_key=KEY, http_retries=0)
    with pytest.raises(VLMConnectionError, match="'box'.*cannot reach"):
        VLMEstimator(cfg).assess(make_scene([("box", "box", crop(9))]))
    assert KEY not in logs.text


def test_cache_hits_make_no_request_and_saved_cache_reproduces_offline(vlm, logs, tmp_path):
    s = vlm(answer(2, "Ceramic; may chip."), answer(3, "Glass."))
    c1, c2 = crop(10), crop(11)
    scene = make_scene([("mug", "mug", c1), ("glass", "glass", c2)])
    est = VLMEstimator(config(s))
    first = est.assess(scene)
    assert len(s.requests) == 2 and first.info["cache_hits"] == 0
    again = est.assess(scene)
    assert len(s.requests) == 2, "a cached object was asked again"
    assert again.info == {**first.info, "requests": 0, "cache_hits": 2}
    assert again.levels() == first.levels() and all(a.cached for a in again.assessments)
    # same label, other pixels: a new question
    est.assess(make_scene([("mug", "mug", crop(12))]))
    assert len(s.requests) == 3

    path = est.cache.save(tmp_path / "risk_cache.json")
    assert KEY not in path.read_text()
    dead = vlm({"status": 500, "body": "must not be called"})
    offline = VLMEstimator(config(dead), AssessmentCache.load(path))
    rep = offline.assess(scene)
    assert rep.levels() == first.levels() and [a.rationale for a in rep.assessments] == [
        a.rationale for a in first.assessments
    ]
    assert dead.requests == []
    other_model = VLMEstimator(
        dataclasses.replace(config(dead), model="other", http_retries=0), AssessmentCache.load(path)
    )
    with pytest.raises(VLMHTTPError):  # the fingerprint includes the model
        other_model.assess(scene)
    # the assessment saved with the scene carries level and rationale
    out = apply_report(scene, first)
    assert [(o.risk_level, o.risk_rationale) for o in out.objects] == [(2, "Ceramic; may chip."), (3, "Glass.")]
    assert out.metadata["risk"]["model"] == "test-vlm" and "api_key" not in json.dumps(out.metadata)


def test_cache_file_errors_name_the_entry(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(
        json.dumps(
            {
                "format": "casco-risk-cache",
                "version": 1,
                "entries": {"abc": {"level": 9, "rationale": "r", "model": "m", "label": "l", "object": "o"}},
            }
        )
    )
    with pytest.raises(RiskCacheError, match=r"entries\['abc'\].level"):
        AssessmentCache.load(p)
    p.write_text("{not json")
    with pytest.raises(RiskCacheError, match="not valid JSON"):
        AssessmentCache.load(p)


def test_object_without_crop_or_label_falls_back_without_a_request(vlm, logs):
    s = vlm(answer(1, "Sturdy."))
    rep = VLMEstimator(config(s), default_level=RiskLevel.HIGH).assess(
        make_scene([("seg_1", "unknown", None), ("seg_2", "book", None), ("seg_3", "object", crop(13))])
    )
    assert rep.fallbacks == ("seg_1",) and rep["seg_1"].level == RiskLevel.HIGH
    assert len(s.requests) == 2  # the labelled object without crop and the crop without label were asked
    assert all(p["type"] == "text" for p in s.requests[0]["body"]["messages"][1]["content"])
    assert "No label is known" in s.requests[1]["body"]["messages"][1]["content"][0]["text"]
    assert_key_safe(s, logs)


def test_config_from_env_hides_the_key():
    env = {
        "CASCO_VLM_BASE_URL": "http://127.0.0.1:9/v1",
        "CASCO_VLM_MODEL": "qwen2.5-vl",
        "OPENAI_API_KEY": KEY,
        "CASCO_VLM_TIMEOUT": "12",
    }
    cfg = VLMConfig.from_env(env)
    assert (cfg.base_url, cfg.model, cfg.timeout_s, cfg.api_key.reveal()) == (
        "http://127.0.0.1:9/v1",
        "qwen2.5-vl",
        12.0,
        KEY,
    )
    assert KEY not in repr(cfg) and KEY not in str(cfg) and "***" in repr(cfg)
    with pytest.raises(TypeError):
        json.dumps(dataclasses.asdict(cfg))
    assert VLMConfig.from_env({**env, "CASCO_VLM_API_KEY": "sk-other"}).api_key.reveal() == "sk-other"
    assert VLMConfig.from_env(env, model="override").model == "override"
    with pytest.raises(ConfigError, match="CASCO_VLM_BASE_URL"):
        VLMConfig.from_env({})
    with pytest.raises(ConfigError, match="CASCO_VLM_MODEL"):
        VLMConfig.from_env({"CASCO_VLM_BASE_URL": "http://h/v1"})
    with pytest.raises(ConfigError, match="must not contain credentials") as ei:
        VLMConfig(base_url=f"https://user:{KEY}@h/v1", model="m")
    assert KEY not in str(ei.value)
    with pytest.raises(ConfigError, match="query string"):
        VLMConfig(base_url=f"https://h/v1?key={KEY}", model="m")
    with pytest.raises(ConfigError, match="http:// or https://"):
        VLMConfig(base_url="ftp://h/v1", model="m")
    assert VLMConfig.from_env({**env, "CASCO_VLM_IMAGES": "0"}).images is False
    assert VLMConfig.from_env(env).images is True and VLMConfig.from_env(env).system_role is True
    assert VLMConfig.from_env({**env, "CASCO_VLM_SYSTEM_ROLE": "no"}).system_role is False
    with pytest.raises(ConfigError, match="CASCO_VLM_IMAGES"):
        VLMConfig.from_env({**env, "CASCO_VLM_IMAGES": "maybe"})
    with pytest.raises(ConfigError, match="response_format must be one of json_schema"):
        VLMConfig(base_url="http://h/v1", model="m", response_format="json")


@pytest.mark.parametrize(
    "content, expected",
    [
        ('{"level": 2, "rationale": "ok"}', (2, "ok")),
        ('Sure! {"level": 4.0, "rationale": " hot\\n  water "} hope that helps', (4, "hot water")),
        ([{"type": "text", "text": '{"level": 0, "rationale": "soft"}'}], (0, "soft")),
    ],
)
def test_parse_answer_accepts(content, expected):
    level, rat = parse_answer(content)
    assert (int(level), rat) == expected


@pytest.mark.parametrize(
    "content, problem",
    [
        ("", "empty"),
        ("[1, 2]", "not an object"),
        ('{"rationale": "x"}', 'no "level"'),
        ('{"level": "high", "rationale": "x"}', "must be an integer"),
        ('{"level": true, "rationale": "x"}', "must be an integer"),
        ('{"level": -1, "rationale": "x"}', "out of range"),
        ('{"level": 2.5, "rationale": "x"}', "must be an integer"),
        ('{"level": 2, "rationale": ""}', "rationale"),
        ('{"level": 2}', "rationale"),
        ('{"level": 0, "rationale": " <one short sentence> "}', "placeholder"),
    ],
)
def test_parse_answer_rejects(content, problem):
    with pytest.raises(_BadAnswer, match=problem):
        parse_answer(content)


def test_cli_vlm_reads_key_from_env_and_keeps_a_cache(vlm, logs, tmp_path, monkeypatch, capsys):
    from casco_robot.scene_file import load_scene, save_scene
    from risk.cli import risk_main

    s = vlm(answer(3, "Glass, may shatter."))
    path = save_scene(make_scene([("vase", "vase", crop(20))]), tmp_path / "scene")
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.setenv("CASCO_VLM_API_KEY", KEY)
    cache = tmp_path / "cache.json"
    argv = [
        str(path),
        "--estimator",
        "vlm",
        "--vlm-base-url",
        s.base_url,
        "--vlm-model",
        "test-vlm",
        "--cache",
        str(cache),
        "--save",
    ]
    assert risk_main(argv) == 0
    assert risk_main(argv) == 0  # second run answered from the cache file
    out, err = capsys.readouterr()
    assert "Glass, may shatter." in out and "vlm (cached)" in out
    assert len(s.requests) == 1
    assert load_scene(path).objects[0].risk_level == 3
    assert KEY not in (path / "scene.json").read_text() and KEY not in cache.read_text()
    assert_key_safe(s, logs, out, err)


def test_chain_asks_the_vlm_only_about_what_the_table_does_not_know(vlm, logs):
    from risk import FallbackChain, LabelTableEstimator

    s = vlm(answer(1, "A closed cardboard parcel."))
    scene = make_scene([("mug", "mug", crop(30)), ("seg_7", "unknown", crop(31)), ("seg_8", "object", None)])
    rep = FallbackChain([LabelTableEstimator(), VLMEstimator(config(s))]).assess(scene)
    assert [a.source for a in rep.assessments] == ["table", "vlm", "default"]
    assert rep.fallbacks == ("seg_8",) and rep["seg_7"].level == RiskLevel.LOW
    assert len(s.requests) == 1 and rep.info["vlm.requests"] == 1
    assert_key_safe(s, logs)


def test_cli_vlm_text_only_sends_no_crop(vlm, logs, tmp_path, monkeypatch, capsys):
    from casco_robot.scene_file import save_scene
    from risk.cli import risk_main

    s = vlm(answer(2, "Ceramic."))
    path = save_scene(make_scene([("mug", "mug", crop(21))]), tmp_path / "scene")
    monkeypatch.setenv("CASCO_VLM_API_KEY", KEY)
    assert (
        risk_main(
            [str(path), "--estimator", "vlm", "--vlm-base-url", s.base_url, "--vlm-model", "m", "--vlm-text-only"]
        )
        == 0
    )
    assert "Ceramic." in capsys.readouterr().out
    assert len(s.requests) == 1 and isinstance(s.requests[0]["body"]["messages"][1]["content"], str)
    assert_key_safe(s, logs)


def test_bench_risk_vlm_scores_a_model_against_the_label_table(vlm, capsys, tmp_path):
    from experiments.bench_risk_vlm import main

    s = vlm(answer(1, "Light."))  # the first 9 shipped categories are 8 negligible ones and a low one
    out = tmp_path / "bench.json"
    assert main(["--base-url", s.base_url, "--model", "m", "--limit", "9", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    for key in ("vlm", "vlm,table"):
        r = doc[key]
        assert r["n"] == 9 and r["exact"] == pytest.approx(1 / 9) and r["within_one"] == 1.0
        assert r["confusion"][0][1] == 8 and r["confusion"][1][1] == 1
    assert doc["vlm,table"]["sources"] == {"vlm": 9, "table": 0, "default": 0}
    assert len(s.requests) == 18 and all(isinstance(r["body"]["messages"][1]["content"], str) for r in s.requests)
    assert "exact agreement 11.1%, within one level 100.0%" in capsys.readouterr().out


def test_without_a_system_role_the_instructions_open_the_user_turn(vlm, logs):
    from risk.vlm import SYSTEM_PROMPT

    s = vlm(answer(2, "Ceramic."), answer(3, "Glass."))
    VLMEstimator(config(s, images=False, system_role=False)).assess(make_scene([("mug", "mug", None)]))
    VLMEstimator(config(s, system_role=False)).assess(make_scene([("vase", "vase", crop(60))]))
    text_only, with_crop = (r["body"]["messages"] for r in s.requests)
    assert [m["role"] for m in text_only] == ["user"] and text_only[0]["content"].startswith(SYSTEM_PROMPT + "\n\n")
    assert "'mug'" in text_only[0]["content"]
    assert [m["role"] for m in with_crop] == ["user"] and with_crop[0]["content"][0] == {
        "type": "text",
        "text": SYSTEM_PROMPT,
    }
    assert [p["type"] for p in with_crop[0]["content"]] == ["text", "text", "image_url"]
    assert_key_safe(s, logs)
