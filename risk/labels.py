"""The label table: a shipped, documented file of household categories and their risk levels.

Matching is by normalized word sequences: lowercase, anything but letters and digits is a
space, trailing instance numbers are dropped ("mug_01" -> "mug"), plurals become singular.
A label matches the longest category phrase (name or synonym) it contains; among equally
long phrases the last one wins, since English puts the head noun last ("glass bottle" is a
bottle; "bottle of wine" is caught by its own synonym), and then the higher level, to err on
the careful side.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from casco_robot.label_words import normalize_label
from risk.errors import LabelTableError
from risk.levels import RiskLevel

TABLE_FORMAT = "casco-risk-labels"
TABLE_VERSION = 1

# Labels a real camera pipeline produces when it has no idea what an object is.
GENERIC_WORDS = frozenset(
    "unknown object objects thing item segment cluster blob unlabeled unlabelled none null na n a obj unk movable instance".split()
)


def is_generic_label(label: str | None) -> bool:
    """True for labels that say nothing about the object ("unknown", "object_3", "segment 12", "")."""
    if label is None:
        return True
    return all(w in GENERIC_WORDS for w in normalize_label(label))


@dataclass(frozen=True)
class LabelCategory:
    """One row of the table: a category name, its level, why, and other words for it."""

    name: str
    level: RiskLevel
    rationale: str
    synonyms: tuple[str, ...] = ()


@dataclass(frozen=True)
class LabelMatch:
    category: LabelCategory
    phrase: str  # the name or synonym that matched, as written in the table


class LabelTable:
    """Categories indexed by normalized phrase. Load the shipped table with ``LabelTable.load()``."""

    def __init__(self, categories: list[LabelCategory], source: str = "<memory>") -> None:
        self.categories = tuple(categories)
        self.source = source
        self._index: dict[tuple[str, ...], tuple[LabelCategory, str]] = {}
        for c in self.categories:
            for phrase in (c.name, *c.synonyms):
                key = normalize_label(phrase)
                if not key:
                    raise LabelTableError(source, f"category '{c.name}'", f"phrase {phrase!r} has no words")
                prev = self._index.get(key)
                if prev is not None and prev[0].name != c.name:
                    raise LabelTableError(
                        source,
                        f"category '{c.name}'",
                        f"phrase {phrase!r} is also claimed by category '{prev[0].name}' (as {prev[1]!r})",
                    )
                self._index.setdefault(key, (c, phrase))
        self._longest = max((len(k) for k in self._index), default=0)

    def __len__(self) -> int:
        return len(self.categories)

    def category(self, name: str) -> LabelCategory:
        for c in self.categories:
            if c.name == name:
                return c
        raise KeyError(f"no category '{name}' in label table {self.source}")

    def match(self, label: str) -> LabelMatch | None:
        """The category a label names, or None if no table phrase occurs in it."""
        words = normalize_label(label)
        best = None
        best_key = None
        for i in range(len(words)):
            for j in range(i + 1, min(len(words), i + self._longest) + 1):
                hit = self._index.get(words[i:j])
                if hit is None:
                    continue
                rank = (j - i, j, int(hit[0].level))
                if best_key is None or rank > best_key:
                    best, best_key = hit, rank
        return None if best is None else LabelMatch(best[0], best[1])

    @classmethod
    def load(cls, path: str | Path | None = None) -> LabelTable:
        """Read a label table (TOML or JSON, same schema); without a path, the shipped ``risk/data/labels.toml``."""
        if path is None:
            ref = resources.files("risk") / "data" / "labels.toml"
            text, source, kind = ref.read_text(encoding="utf-8"), "risk/data/labels.toml", "toml"
        else:
            p = Path(path)
            source = str(p)
            if not p.is_file():
                raise LabelTableError(source, "<file>", "no such label table file")
            from casco_robot.textfile import NotText, decode_text

            try:
                text = decode_text(p.read_bytes())
            except NotText as e:
                raise LabelTableError(source, "<file>", e.problem) from None
            kind = "json" if p.suffix.lower() == ".json" else "toml"
        try:
            doc = json.loads(text) if kind == "json" else tomllib.loads(text)
        except (json.JSONDecodeError, tomllib.TOMLDecodeError) as e:
            raise LabelTableError(source, "<file>", f"not valid {kind.upper()}: {e}") from None
        return cls.from_dict(doc, source)

    @classmethod
    def from_dict(cls, doc: dict, source: str = "<memory>") -> LabelTable:
        if doc.get("format") != TABLE_FORMAT:
            raise LabelTableError(source, "format", f"expected {TABLE_FORMAT!r}, got {doc.get('format')!r}")
        if doc.get("version") != TABLE_VERSION:
            raise LabelTableError(
                source,
                "version",
                f"unsupported version {doc.get('version')!r}; this build reads version {TABLE_VERSION}",
            )
        rows = doc.get("category")
        if not isinstance(rows, list) or not rows:
            raise LabelTableError(source, "category", "expected a non-empty list of categories")
        cats = []
        for k, row in enumerate(rows):
            where = f"category[{k}]"
            if not isinstance(row, dict):
                raise LabelTableError(source, where, "expected a table with name, level, rationale, synonyms")
            name = row.get("name")
            if not isinstance(name, str) or not name.strip():
                raise LabelTableError(source, f"{where}.name", f"expected a non-empty string, got {name!r}")
            where = f"category[{k}] '{name}'"
            try:
                level = RiskLevel.parse(row.get("level"))
            except Exception as e:
                raise LabelTableError(source, f"{where}.level", str(e)) from None
            rationale = row.get("rationale")
            if not isinstance(rationale, str) or not rationale.strip():
                raise LabelTableError(source, f"{where}.rationale", "expected a non-empty string")
            syn = row.get("synonyms", [])
            if not isinstance(syn, list) or not all(isinstance(s, str) for s in syn):
                raise LabelTableError(source, f"{where}.synonyms", "expected a list of strings")
            unknown = set(row) - {"name", "level", "rationale", "synonyms"}
            if unknown:
                raise LabelTableError(
                    source, where, f"unknown keys {sorted(unknown)}; valid keys are name, level, rationale, synonyms"
                )
            cats.append(LabelCategory(name.strip(), level, rationale.strip(), tuple(syn)))
        return cls(cats, source)
