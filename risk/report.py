"""Risk reports: the estimator protocol, per-object assessments, applying them to a scene, r_i for the planner."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from casco_robot.scene import Scene
from risk.errors import RiskError, RiskNotAssessedError
from risk.levels import RiskLevel, RiskWeights

Source = Literal["table", "manual", "vlm", "default"]
SOURCES = ("table", "manual", "vlm", "default")


@dataclass(frozen=True)
class ObjectAssessment:
    """One object's risk: level, a short rationale, and where it came from.

    ``source`` is "table" (label table), "manual" (scene file), "vlm" (model answer, possibly
    from the cache: ``cached``) or "default" (no usable label/crop: the configured fallback).
    ``never_disturb`` asks for a hard constraint on this object.
    """

    name: str
    level: RiskLevel
    rationale: str
    source: Source
    never_disturb: bool = False
    cached: bool = False

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise RiskError(
                f"object '{self.name}': unknown assessment source {self.source!r}; valid sources are {list(SOURCES)}"
            )
        object.__setattr__(self, "level", RiskLevel.parse(self.level))


@dataclass(frozen=True)
class RiskReport:
    """Assessments of every object of a scene, in scene order, and what produced them.

    ``info`` holds estimator details worth keeping with the scene (model, prompt version,
    request and cache-hit counts); it never holds credentials.
    """

    estimator: str
    assessments: tuple[ObjectAssessment, ...]
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [a.name for a in self.assessments]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise RiskError(f"risk report assesses objects more than once: {dup}")

    @property
    def fallbacks(self) -> tuple[str, ...]:
        """Names of the objects that got the default level because nothing better was known."""
        return tuple(a.name for a in self.assessments if a.source == "default")

    def __getitem__(self, name: str) -> ObjectAssessment:
        for a in self.assessments:
            if a.name == name:
                return a
        raise KeyError(f"no assessment for object '{name}'; assessed objects are {[a.name for a in self.assessments]}")

    def levels(self) -> dict[str, RiskLevel]:
        return {a.name: a.level for a in self.assessments}


@runtime_checkable
class RiskEstimator(Protocol):
    """Anything that assigns every movable object of a scene a risk level.

    Estimators do not modify the scene; ``apply_report`` does that. They must assess every
    object and mark the ones that fell back to a default level with source "default".
    """

    name: str

    def assess(self, scene: Scene) -> RiskReport: ...


def apply_report(scene: Scene, report: RiskReport, *, critical_never_disturb: bool = False) -> Scene:
    """A copy of ``scene`` with each object's risk_level, risk_rationale and never_disturb set from ``report``.

    A never_disturb flag already set in the scene is kept (a user's hard constraint is never
    dropped). With ``critical_never_disturb`` every critical object also becomes a hard
    constraint. A summary (estimator, sources, fallbacks, info) lands in
    ``scene.metadata["risk"]`` so a saved scene records how its levels were obtained.
    """
    by_name = {a.name: a for a in report.assessments}
    names = list(scene.object_names)
    missing = [n for n in names if n not in by_name]
    extra = [n for n in by_name if n not in names]
    if missing or extra:
        raise RiskError(
            f"risk report from '{report.estimator}' does not match scene '{scene.name}': missing objects {missing}, unknown objects {extra}"
        )
    objects = []
    for o in scene.objects:
        a = by_name[o.name]
        hard = o.never_disturb or a.never_disturb or (critical_never_disturb and a.level == RiskLevel.CRITICAL)
        objects.append(replace(o, risk_level=int(a.level), risk_rationale=a.rationale, never_disturb=bool(hard)))
    meta = dict(scene.metadata)
    meta["risk"] = {
        "estimator": report.estimator,
        "sources": {a.name: a.source for a in report.assessments},
        "fallbacks": list(report.fallbacks),
        "critical_never_disturb": bool(critical_never_disturb),
        **{k: v for k, v in report.info.items() if isinstance(v, (str, int, float, bool)) or v is None},
    }
    return replace(scene, objects=objects, metadata=meta)


def _require_levels(scene: Scene) -> list[int]:
    """Every object's level, in scene order; RiskNotAssessedError naming the objects that have none."""
    levels = [o.risk_level for o in scene.objects]
    missing = [o.name for o, level in zip(scene.objects, levels) if level is None]
    if missing:
        raise RiskNotAssessedError(
            missing, "run a risk estimator (casco-robot risk SCENE --save) or set risk_level in the scene file"
        )
    return [int(level) for level in levels if level is not None]


def risks_vector(scene: Scene, weights: RiskWeights | None = None) -> np.ndarray:
    """r_i = w_{level_i} for every movable object, in scene order (float array of length m).

    Raises RiskNotAssessedError naming the objects that have no level. never_disturb objects
    keep their weight here; the transition model treats them as hard constraints.
    """
    w = (weights or RiskWeights()).as_array()
    return np.array([w[level] for level in _require_levels(scene)], dtype=float)


def never_disturb_mask(scene: Scene) -> np.ndarray:
    """Boolean array (scene order): True for objects whose displacement is a planning failure."""
    return np.array([bool(o.never_disturb) for o in scene.objects], dtype=bool)


def format_risk_table(scene: Scene, report: RiskReport | None = None, weights: RiskWeights | None = None) -> str:
    """A plain-text table of each object's level, weight, source and rationale (what ``casco-robot risk`` prints).

    Without a report, the levels already stored in the scene are shown (source "scene").
    """
    w = weights or RiskWeights()
    rows: list[tuple[str, ...]] = []
    by_name = {a.name: a for a in report.assessments} if report is not None else {}
    for o in scene.objects:
        a = by_name.get(o.name)
        if a is not None:
            level, rationale, source, hard = (
                a.level,
                a.rationale,
                a.source + (" (cached)" if a.cached else ""),
                a.never_disturb or o.never_disturb,
            )
        elif o.risk_level is not None:
            level, rationale, source, hard = RiskLevel(o.risk_level), o.risk_rationale or "", "scene", o.never_disturb
        else:
            level, rationale, source, hard = None, "not assessed", "-", o.never_disturb
        lvl = f"{int(level)} {level.label}" if level is not None else "-"
        weight = f"{w[level]:g}" if level is not None else "-"
        rows.append((o.name, o.label, lvl, weight, source, "yes" if hard else "", rationale))
    header = ("object", "label", "level", "weight", "source", "never_disturb", "rationale")
    widths = [max(len(header[k]), *(len(r[k]) for r in rows)) if rows else len(header[k]) for k in range(6)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.ljust(widths[k]) for k, c in enumerate(cells[:6])) + "  " + cells[6]

    out = [
        f"risk of scene '{scene.name}'" + (f" (estimator: {report.estimator})" if report is not None else ""),
        line(header),
    ]
    out += [line(r) for r in rows]
    if report is not None and report.fallbacks:
        out.append(
            f"default level used for {len(report.fallbacks)} object(s) the estimator could not assess: {', '.join(report.fallbacks)}"
        )
    return "\n".join(out).rstrip() + "\n"
