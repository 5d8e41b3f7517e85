"""The offline estimators: the label table (the default) and manual levels from the scene file."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from casco_robot.scene import Scene
from risk.errors import RiskNotAssessedError
from risk.labels import LabelTable, is_generic_label, normalize_label
from risk.levels import RiskLevel
from risk.report import ObjectAssessment, RiskEstimator, RiskReport

# An object nobody could name is assumed to matter somewhat: neither free to push around
# (negligible) nor treated like glassware. With every object unknown this makes planning
# uniform-cost, which is the honest thing to do without semantics.
DEFAULT_LEVEL = RiskLevel.MEDIUM


def default_assessment(name: str, label: str, level: RiskLevel, why: str) -> ObjectAssessment:
    """The fallback assessment, with a rationale that says it is one."""
    return ObjectAssessment(
        name,
        RiskLevel.parse(level),
        f"default level ({RiskLevel.parse(level).label}): {why} (label '{label}')",
        "default",
    )


@dataclass
class LabelTableEstimator:
    """Levels from the label table by the object's label; unknown or generic labels get ``default_level``.

    Fields: ``table`` (None = the shipped table), ``default_level`` for labels the table does
    not know (reported as fallbacks).
    """

    table: LabelTable | None = None
    default_level: RiskLevel = DEFAULT_LEVEL
    name: str = field(default="table", init=False)

    def __post_init__(self) -> None:
        self.default_level = RiskLevel.parse(self.default_level)
        if self.table is None:
            self.table = LabelTable.load()

    def assess(self, scene: Scene) -> RiskReport:
        table = self.table
        assert table is not None  # __post_init__ loads the shipped table when none is given
        out = []
        for o in scene.objects:
            if is_generic_label(o.label):
                out.append(default_assessment(o.name, o.label, self.default_level, "no semantic label"))
                continue
            m = table.match(o.label)
            if m is None:
                out.append(default_assessment(o.name, o.label, self.default_level, "label not in the label table"))
                continue
            c = m.category
            same = normalize_label(o.label) == normalize_label(c.name)
            out.append(
                ObjectAssessment(
                    o.name,
                    c.level,
                    c.rationale if same else f"{c.rationale} (label '{o.label}' read as '{c.name}')",
                    "table",
                )
            )
        return RiskReport(
            self.name, tuple(out), {"label_table": table.source, "default_level": int(self.default_level)}
        )


@dataclass
class ManualEstimator:
    """Levels already written in the scene file (risk_level / risk_rationale).

    Fields: ``missing`` = "error" (raise RiskNotAssessedError naming the objects without a
    level) or "default" (give them ``default_level`` and report them as fallbacks).
    """

    missing: Literal["error", "default"] = "error"
    default_level: RiskLevel = DEFAULT_LEVEL
    name: str = field(default="manual", init=False)

    def __post_init__(self) -> None:
        if self.missing not in ("error", "default"):
            from casco_robot.errors import ConfigError

            raise ConfigError(f"ManualEstimator.missing must be 'error' or 'default', got {self.missing!r}")
        self.default_level = RiskLevel.parse(self.default_level)

    def assess(self, scene: Scene) -> RiskReport:
        unset = [o.name for o in scene.objects if o.risk_level is None]
        if unset and self.missing == "error":
            raise RiskNotAssessedError(
                unset,
                "the manual estimator needs risk_level in the scene file for every object (or use missing='default')",
            )
        out = []
        for o in scene.objects:
            if o.risk_level is None:
                out.append(default_assessment(o.name, o.label, self.default_level, "no level in the scene file"))
            else:
                out.append(
                    ObjectAssessment(
                        o.name,
                        RiskLevel(o.risk_level),
                        o.risk_rationale or "set in the scene file",
                        "manual",
                        never_disturb=o.never_disturb,
                    )
                )
        return RiskReport(self.name, tuple(out), {"default_level": int(self.default_level)})


@dataclass
class FallbackChain:
    """Estimators tried in order: each one assesses only the objects the previous ones fell back on.

    E.g. ``FallbackChain([ManualEstimator(missing="default"), LabelTableEstimator()])`` keeps
    the levels written in the scene file and fills the rest from the table; ``[table, vlm]``
    asks the VLM only about labels the table does not know. The last estimator's fallbacks
    stand as the report's fallbacks.
    """

    estimators: list[RiskEstimator]
    name: str = field(default="", init=False)

    def __post_init__(self) -> None:
        if not self.estimators:
            from casco_robot.errors import ConfigError

            raise ConfigError("FallbackChain needs at least one estimator")
        self.name = "+".join(e.name for e in self.estimators)

    def assess(self, scene: Scene) -> RiskReport:
        from dataclasses import replace

        final: dict[str, ObjectAssessment] = {}
        info: dict[str, object] = {}
        todo = list(scene.objects)
        for k, est in enumerate(self.estimators):
            if not todo:
                break
            rep = est.assess(replace(scene, objects=todo))
            info.update({f"{est.name}.{key}": v for key, v in rep.info.items()})
            last = k == len(self.estimators) - 1
            for a in rep.assessments:
                if a.source != "default" or last:
                    final[a.name] = a
            todo = [o for o in todo if o.name not in final]
        return RiskReport(self.name, tuple(final[o.name] for o in scene.objects), info)
