"""The VLM estimator against a real model: llama-cpp-python's server with Gemma 3 270M on loopback.

Opt-in (``-m local_vlm``): it needs the local-vlm extra, whose llama-cpp-python builds from
source for ~10 minutes, and a few seconds of CPU per object.
"""

from __future__ import annotations

import time

import pytest

from casco_robot.scenarios import tabletop
from risk import RiskLevel, VLMEstimator
from risk.local import LocalModelServer, local_vlm_available

pytestmark = pytest.mark.local_vlm

TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def server():
    reason = local_vlm_available()
    if reason:
        pytest.skip(reason)
    with LocalModelServer() as s:
        yield s


def test_real_model_gives_every_object_of_a_scene_a_valid_level_within_the_timeout(server):
    scene = tabletop(seed=0, n_objects=10)
    est = VLMEstimator(server.config(timeout_s=TIMEOUT_S, http_retries=0))
    t0 = time.perf_counter()
    rep = est.assess(scene)
    wall = time.perf_counter() - t0
    assert [a.name for a in rep.assessments] == [o.name for o in scene.objects]
    assert all(a.source == "vlm" and isinstance(a.level, RiskLevel) and a.rationale for a in rep.assessments)
    # llama-cpp-python refuses the OpenAI json_schema form; the client must have found the form it takes
    assert rep.info["response_format"] == "json_object_schema"
    # one refused request, then one answer per object (invalid answers would have cost more)
    assert rep.info["requests"] <= len(scene.objects) + 1 + 2, rep.info
    assert wall < TIMEOUT_S * len(scene.objects)
    print(
        f"\n{len(scene.objects)} objects in {wall:.1f} s ({wall / len(scene.objects):.2f} s/object, server up in {server.startup_s:.1f} s), {rep.info['requests']} requests"
    )
    for a in rep.assessments:
        print(f"  {a.name:20s} {int(a.level)} {a.rationale}")
