"""Assessment cache: VLM answers keyed by an object fingerprint, kept per session and savable as JSON.

File format ``casco-risk-cache`` version 1::

    {"format": "casco-risk-cache", "version": 1,
     "entries": {"<sha256 fingerprint>": {"level": 0..4, "rationale": str,
                                          "model": str, "label": str, "object": str,
                                          "digest": "<sha256 of the fingerprint and answer>"}}}

The fingerprint (``fingerprint``) hashes the prompt version, model, label hint and the crop's
shape, dtype and bytes, so a cached answer is reused only for the same question about the
same pixels. Loading a saved cache makes a planning episode's risks reproducible offline.
Each entry carries a digest binding its answer to its fingerprint (like the roadmap cache), so a
hand-edited level is not served as the VLM's answer: an entry whose digest is missing or does
not match is dropped with a ``RiskCacheWarning`` and the object is asked again.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from risk.errors import RiskCacheError
from risk.levels import RiskLevel

CACHE_FORMAT = "casco-risk-cache"
CACHE_VERSION = 1


def fingerprint(label: str, crop: np.ndarray | None, model: str, prompt_version: str) -> str:
    """SHA-256 over what determines the question asked: prompt version, model, label, crop pixels."""
    h = hashlib.sha256()
    head = json.dumps([prompt_version, model, label, None if crop is None else [list(crop.shape), str(crop.dtype)]])
    h.update(head.encode("utf-8"))
    if crop is not None:
        h.update(np.ascontiguousarray(crop).tobytes())
    return h.hexdigest()


class RiskCacheWarning(UserWarning):
    """Cache entries were dropped because their digest did not match (edited or corrupted); they are re-assessed."""


def entry_digest(key: str, level: int, rationale: str, model: str, label: str) -> str:
    """SHA-256 over a fingerprint and the answer stored for it."""
    return hashlib.sha256(json.dumps([key, int(level), rationale, model, label]).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class CachedAssessment:
    level: RiskLevel
    rationale: str
    model: str
    label: str
    object: str  # the object's name when it was assessed (informative only)


class AssessmentCache:
    """Fingerprint -> CachedAssessment. Plain dict semantics; ``save``/``load`` use JSON (never pickle)."""

    def __init__(self, entries: dict[str, CachedAssessment] | None = None) -> None:
        self.entries: dict[str, CachedAssessment] = dict(entries or {})

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, key: str) -> bool:
        return key in self.entries

    def get(self, key: str) -> CachedAssessment | None:
        return self.entries.get(key)

    def put(self, key: str, entry: CachedAssessment) -> None:
        self.entries[key] = entry

    def to_json(self) -> dict:
        return {
            "format": CACHE_FORMAT,
            "version": CACHE_VERSION,
            "entries": {
                k: {
                    "level": int(e.level),
                    "rationale": e.rationale,
                    "model": e.model,
                    "label": e.label,
                    "object": e.object,
                    "digest": entry_digest(k, e.level, e.rationale, e.model, e.label),
                }
                for k, e in sorted(self.entries.items())
            },
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write the cache atomically (a temporary file swapped in)."""
        from casco_robot.jsondoc import write_json_atomic

        p = Path(path)
        write_json_atomic(p, self.to_json(), indent=1)
        return p

    @classmethod
    def load(cls, path: str | os.PathLike) -> AssessmentCache:
        """Read and validate a cache file; errors name the file and the bad entry."""
        p = Path(path)
        src = str(p)
        if not p.is_file():
            raise RiskCacheError(src, "<file>", "no such cache file")
        from casco_robot.textfile import NotText, decode_text

        try:
            doc = json.loads(decode_text(p.read_bytes()))
        except NotText as e:
            raise RiskCacheError(src, "<file>", e.problem) from None
        except json.JSONDecodeError as e:
            raise RiskCacheError(src, "<file>", f"not valid JSON: {e}") from None
        if not isinstance(doc, dict) or doc.get("format") != CACHE_FORMAT:
            raise RiskCacheError(src, "format", f"expected {CACHE_FORMAT!r}")
        if doc.get("version") != CACHE_VERSION:
            raise RiskCacheError(
                src, "version", f"unsupported version {doc.get('version')!r}; this build reads version {CACHE_VERSION}"
            )
        entries = doc.get("entries")
        if not isinstance(entries, dict):
            raise RiskCacheError(src, "entries", "expected an object of fingerprint -> assessment")
        out = {}
        dropped = []
        for k, entry in entries.items():
            where = f"entries['{k}']"
            if not isinstance(entry, dict):
                raise RiskCacheError(src, where, "expected an object")
            lv = entry.get("level")
            if isinstance(lv, bool) or not isinstance(lv, int) or not 0 <= lv <= 4:
                raise RiskCacheError(src, f"{where}.level", f"expected an integer 0..4, got {lv!r}")
            for f in ("rationale", "model", "label", "object"):
                if not isinstance(entry.get(f), str):
                    raise RiskCacheError(src, f"{where}.{f}", f"expected a string, got {entry.get(f)!r}")
            if entry.get("digest") != entry_digest(k, lv, entry["rationale"], entry["model"], entry["label"]):
                dropped.append(f"{entry['object']} (level {lv})")
                continue
            out[k] = CachedAssessment(
                RiskLevel(lv), entry["rationale"], entry["model"], entry["label"], entry["object"]
            )
        if dropped:
            warnings.warn(
                f"{src}: {len(dropped)} cache entr{'y' if len(dropped) == 1 else 'ies'} do not match their digest "
                f"(edited or corrupted) and will be assessed again: {', '.join(dropped)}",
                RiskCacheWarning,
                stacklevel=2,
            )
        return cls(out)
