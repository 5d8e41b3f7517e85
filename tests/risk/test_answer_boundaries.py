"""Boundaries of every validated risk input: a VLM answer's level, a risk level given by the user, risk weights.

The values next to the valid range (5, -1, 4.0000001), the ones that only look numeric (strings,
booleans) and -0.0 are each either accepted with a stated meaning or rejected with an error that
names what was wrong; never a bare ValueError and never a silent default.
"""

from __future__ import annotations

import json
import math
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape
from risk.errors import VLMAnswerError
from risk.levels import RiskLevel, RiskWeights
from risk.vlm import VLMConfig, VLMEstimator, _BadAnswer, parse_answer

# -- the VLM answer ------------------------------------------------------------------------------

REJECTED_LEVELS = [
    ("5", "out of range"),  # one past critical
    ("-1", "out of range"),
    ("7", "out of range"),
    ("100000000000000000000", "out of range"),
    ("4.0000001", "must be an integer"),
    ("3.9999999", "must be an integer"),
    ("0.5", "must be an integer"),
    ('"4"', "must be an integer"),  # a string, even of a valid digit
    ('"high"', "must be an integer"),
    ('""', "must be an integer"),
    ("true", "must be an integer"),  # JSON booleans are not levels (True == 1 in Python)
    ("false", "must be an integer"),
    ("null", "must be an integer"),
    ("[3]", "must be an integer"),
    ('{"value": 3}', "must be an integer"),
    ("NaN", "must be an integer"),
    ("Infinity", "must be an integer"),
    ("-Infinity", "must be an integer"),
]


@pytest.mark.parametrize("level, problem", REJECTED_LEVELS)
def test_answer_level_outside_0_to_4_integers_is_rejected(level, problem):
    with pytest.raises(_BadAnswer, match=problem):
        parse_answer('{"level": %s, "rationale": "x"}' % level)


@pytest.mark.parametrize(
    "level, expected", [("0", 0), ("4", 4), ("4.0", 4), ("0.0", 0), ("-0.0", 0), ("-0", 0), ("2e0", 2)]
)
def test_answer_level_integral_numbers_are_read_as_that_level(level, expected):
    # An integral JSON number is the integer it equals: -0.0 is level 0, not "negative".
    lv, _ = parse_answer('{"level": %s, "rationale": "x"}' % level)
    assert type(lv) is RiskLevel and lv == expected


@pytest.mark.parametrize("rationale", ['""', '"   "', "3", "null", "true", '["a"]'])
def test_answer_rationale_must_be_a_non_empty_string(rationale):
    with pytest.raises(_BadAnswer, match="rationale"):
        parse_answer('{"level": 2, "rationale": %s}' % rationale)


class _Server:
    """A loopback chat-completions server answering the given message contents in turn (the last repeats)."""

    def __init__(self, contents):
        self.contents = list(contents)
        self.requests = 0
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                owner.requests += 1
                content = owner.contents[min(owner.requests, len(owner.contents)) - 1]
                data = json.dumps(
                    {"choices": [{"index": 0, "message": {"role": "assistant", "content": content}}]}
                ).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()
        self.base_url = f"http://127.0.0.1:{self.server.server_address[1]}/v1"

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def server():
    made = []

    def start(*contents):
        made.append(_Server(contents))
        return made[-1]

    yield start
    for s in made:
        s.close()


def _scene(name="vase_2", label="vase") -> Scene:
    crop = np.random.default_rng(0).integers(0, 255, (8, 8, 3), dtype=np.uint8)
    obj = MovableObject(name, label, [Shape.box((0.03, 0.03, 0.05))], Pose.of((0.4, 0.0, 0.05)), 0.2, crop=crop)
    return Scene("boundary", [], [obj], (0.0,) * 7, Goal.joints([0.0] * 7))


def _answer(level) -> str:
    return '{"level": %s, "rationale": "a reason"}' % level


@pytest.mark.parametrize("level", ["5", "4.0000001", '"3"', "true", "-1"])
def test_estimator_retries_a_bad_level_then_names_the_object(server, level):
    s = server(_answer(level))
    est = VLMEstimator(VLMConfig(base_url=s.base_url, model="m", max_answer_attempts=3, retry_backoff_s=0.0))
    with pytest.raises(VLMAnswerError) as ei:
        est.assess(_scene())
    assert ei.value.object_name == "vase_2" and ei.value.attempts == 3 and s.requests == 3
    assert "'vase_2'" in str(ei.value) and "3 attempt" in str(ei.value)
    assert len(est.cache) == 0


def test_estimator_recovers_when_a_level_5_answer_is_corrected(server):
    s = server(_answer(5), _answer(4))
    est = VLMEstimator(VLMConfig(base_url=s.base_url, model="m", retry_backoff_s=0.0))
    a = est.assess(_scene())["vase_2"]
    assert a.level == RiskLevel.CRITICAL and s.requests == 2


def test_estimator_reads_minus_zero_as_negligible(server):
    s = server(_answer("-0.0"))
    a = VLMEstimator(VLMConfig(base_url=s.base_url, model="m")).assess(_scene())["vase_2"]
    assert a.level == RiskLevel.NEGLIGIBLE and s.requests == 1


# -- VLM config options ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("timeout_s", 0),
        ("timeout_s", -0.0),
        ("timeout_s", True),
        ("timeout_s", "60"),
        ("timeout_s", math.nan),
        ("max_tokens", 0),
        ("max_tokens", True),
        ("max_image_side", -1),
        ("max_image_side", "512"),
        ("max_answer_attempts", 0),
        ("max_answer_attempts", True),
        ("max_answer_attempts", 3.0),
        ("max_answer_attempts", "3"),
        ("http_retries", -1),
        ("http_retries", True),
        ("http_retries", 1.5),
        ("temperature", 2.0000001),
        ("temperature", -0.1),
        ("temperature", True),
        ("temperature", "0"),
        ("temperature", math.nan),
        ("retry_backoff_s", -1e-9),
        ("retry_backoff_s", "1"),
        ("retry_backoff_s", math.nan),
        ("retry_backoff_s", math.inf),
    ],
)
def test_vlm_config_rejects_values_at_the_boundary_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        VLMConfig(base_url="http://127.0.0.1:1/v1", model="m", **{field: value})


def test_vlm_config_accepts_the_edges_of_the_valid_range():
    c = VLMConfig(
        base_url="http://127.0.0.1:1/v1",
        model="m",
        temperature=2.0,
        http_retries=0,
        max_answer_attempts=1,
        retry_backoff_s=-0.0,
    )
    assert c.temperature == 2.0 and c.http_retries == 0 and c.max_answer_attempts == 1


# -- risk levels given by the user -----------------------------------------------------------------


@pytest.mark.parametrize(
    "value, expected",
    [
        (0, 0),
        (4, 4),
        (np.int64(3), 3),
        ("4", 4),
        (" 2 ", 2),
        ("HIGH", 3),
        ("critical", 4),
        ("negligible", 0),
    ],
)
def test_level_parse_accepts(value, expected):
    assert RiskLevel.parse(value) == expected


@pytest.mark.parametrize(
    "value",
    [
        5,
        -1,
        4.0000001,
        4.0,
        -0.0,
        np.float64(2.0),
        "5",
        "-1",
        "-0",
        "4.0",
        "4.0000001",
        "",
        " ",
        "²",
        "1_0",
        "0x2",
        True,
        False,
        np.bool_(True),
        None,
        [3],
        "very high",
    ],
)
def test_level_parse_rejects_with_the_valid_levels_listed(value):
    with pytest.raises(
        ConfigError, match=r"invalid risk level .*valid levels are 0=negligible, 1=low, 2=medium, 3=high, 4=critical"
    ):
        RiskLevel.parse(value)


# -- risk weights -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(negligible=-1e-300), "'negligible' must be >= 0"),
        (dict(low=math.nan), "'low' must be a finite number"),
        (dict(critical=math.inf), "'critical' must be a finite number"),
        (dict(low=True), "'low' must be a finite number"),
        (dict(low=np.bool_(True)), "'low' must be a finite number"),
        (dict(medium="3"), "'medium' must be a finite number"),
        (dict(high=None), "'high' must be a finite number"),
        (dict(low=3.0000001), "non-decreasing.*'medium'=3.0 is below 'low'=3.0000001"),
        (dict(critical=9.9999999), "non-decreasing.*'critical'=9.9999999 is below 'high'=10.0"),
    ],
)
def test_weights_reject_boundary_values_naming_the_level(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        RiskWeights(**kwargs)


def test_weights_accept_equal_neighbours_numpy_numbers_and_minus_zero():
    w = RiskWeights(-0.0, np.int64(1), np.float32(1.0), 10, 10.0)
    assert w.as_tuple() == (0.0, 1.0, 1.0, 10.0, 10.0)
    assert all(type(v) is float for v in w.as_tuple())
    assert math.copysign(1.0, w[0]) == 1.0  # -0.0 is stored as 0.0, so no "-0" in a risk table


@pytest.mark.parametrize(
    "values, match",
    [
        (["a", 1, 3, 10, 30], "'negligible' must be a finite number, got 'a'"),
        ([0, 1, 3, 10, None], "'critical' must be a finite number, got None"),
        ([0, 1, 3, 10, True], "'critical' must be a finite number, got True"),
        ([0, 1, 3, 10], "need 5 values"),
        ([0, 1, 3, 10, 30, 100], "need 5 values"),
    ],
)
def test_weights_from_sequence_names_the_bad_value(values, match):
    with pytest.raises(ConfigError, match=match):
        RiskWeights.from_sequence(values)


@pytest.mark.parametrize(
    "text, match",
    [
        ("0,1,3,10,nan", "'critical' must be a finite number"),
        ("0,1,3,10,inf", "'critical' must be a finite number"),
        ("0,1,3,10,1e400", "'critical' must be a finite number"),
        ("0,1,3,10,-30", "'critical' must be >= 0"),
        ("0,1,3,10,true", "5 comma-separated numbers"),
        ("0,1,3,10,30,", "5 comma-separated numbers"),
        ("0;1;3;10;30", "5 comma-separated numbers"),
        ("0,1,3,10", "need 5 values"),
    ],
)
def test_weights_parse_rejects_boundary_text(text, match):
    with pytest.raises(ConfigError, match=match):
        RiskWeights.parse(text)


def test_weights_parse_accepts_minus_zero_and_spaces():
    assert RiskWeights.parse("-0, 1 ,3,10, 30").as_tuple() == (0.0, 1.0, 3.0, 10.0, 30.0)
