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

This module holds the question (config, prompt, scene context) and the estimator; the answer's
schema and its parser are in :mod:`risk.vlm_answer`, the HTTP client in :mod:`risk.vlm_client`.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
from dataclasses import dataclass, field

import numpy as np

from casco_robot.scene import MovableObject, Scene
from risk.cache import AssessmentCache, CachedAssessment, fingerprint
from risk.errors import RiskError, VLMAnswerError
from risk.estimators import DEFAULT_LEVEL, default_assessment
from risk.labels import is_generic_label
from risk.levels import RiskLevel
from risk.report import ObjectAssessment, RiskReport
from risk.vlm_answer import (
    _EXCERPT,
    ANSWER_MAX_TOKENS,
    ANSWER_SCHEMA,
    MAX_RATIONALE_CHARS,
    RESPONSE_FORMATS,
    SCHEMA_NAME,
    _BadAnswer,
    parse_answer,
)
from risk.vlm_client import MAX_RESPONSE_BYTES, ChatClient
from risk.vlm_config import (
    ENV_API_KEY,
    ENV_API_KEY_FALLBACK,
    ENV_BASE_URL,
    ENV_IMAGES,
    ENV_MODEL,
    ENV_SYSTEM_ROLE,
    ENV_TIMEOUT,
    MAX_TIMEOUT_S,
    ApiKey,
    VLMConfig,
)

# The answer's schema and parser live in risk.vlm_answer, the HTTP client in risk.vlm_client;
# importable from here too.
__all__ = [
    "ANSWER_MAX_TOKENS",
    "ANSWER_SCHEMA",
    "ENV_API_KEY",
    "ENV_API_KEY_FALLBACK",
    "ENV_BASE_URL",
    "ENV_IMAGES",
    "ENV_MODEL",
    "ENV_SYSTEM_ROLE",
    "ENV_TIMEOUT",
    "MAX_RATIONALE_CHARS",
    "MAX_RESPONSE_BYTES",
    "MAX_TIMEOUT_S",
    "NEARBY_M",
    "PROMPT_VERSION",
    "RESPONSE_FORMATS",
    "SCHEMA_NAME",
    "SYSTEM_PROMPT",
    "ApiKey",
    "ChatClient",
    "VLMConfig",
    "VLMEstimator",
    "encode_crop_png",
    "parse_answer",
    "scene_context",
]

log = logging.getLogger(__name__)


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


# Scene context for a text-only model: objects whose footprints are closer than this are "nearby".
NEARBY_M = 0.10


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
