"""The answer the VLM risk estimator asks for and how it is read: the JSON schema of
``{"level": 0..4, "rationale": "..."}``, the structured-output forms a server may be asked for it
with, and :func:`parse_answer`, which accepts only a valid answer and otherwise says what was
wrong (the estimator shows that to the model when it asks again).
"""

from __future__ import annotations

import json
import re

from risk.levels import RiskLevel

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
