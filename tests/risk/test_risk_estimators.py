"""Levels, weights, the label table, the manual estimator, reports applied to scenes, the risk table."""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.errors import ConfigError
from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape, StaticObstacle
from casco_robot.scene_file import load_scene, save_scene
from risk import (
    LabelTable,
    LabelTableError,
    LabelTableEstimator,
    ManualEstimator,
    ObjectAssessment,
    RiskError,
    RiskEstimator,
    RiskLevel,
    RiskNotAssessedError,
    RiskReport,
    RiskWeights,
    apply_report,
    format_risk_table,
    is_generic_label,
    never_disturb_mask,
    risks_vector,
)


def make_scene(specs) -> Scene:
    """specs: (name, label, risk_level or None, never_disturb) per object; boxes on a table."""
    rng = np.random.default_rng(0)
    objs = []
    for i, (name, label, level, hard) in enumerate(specs):
        objs.append(
            MovableObject(
                name,
                label,
                [Shape.box((0.03, 0.03, 0.05))],
                Pose.of((0.4 + 0.1 * i, 0.0, 0.05)),
                0.2,
                risk_level=level,
                risk_rationale=None if level is None else f"manual {name}",
                never_disturb=hard,
                crop=rng.integers(0, 255, (6, 5, 3), dtype=np.uint8),
            )
        )
    table = StaticObstacle("table", [Shape.box((0.6, 0.6, 0.02))], Pose.of((0.5, 0.0, -0.02)))
    return Scene("risk-test", [table], objs, (0.0,) * 7, Goal.joints([0.0] * 7))


# ----------------------------------------------------------------------------- levels and weights


def test_level_parse_accepts_ints_digits_names_and_names_valid_levels_on_error():
    assert RiskLevel.parse(3) is RiskLevel.HIGH
    assert RiskLevel.parse("4") is RiskLevel.CRITICAL
    assert RiskLevel.parse(" Medium ") is RiskLevel.MEDIUM
    for bad in (5, -1, "severe", True, 2.5):
        with pytest.raises(ConfigError, match="valid levels are 0=negligible"):
            RiskLevel.parse(bad)


def test_default_weights_and_lookup():
    w = RiskWeights()
    assert w.as_tuple() == (0.0, 1.0, 3.0, 10.0, 30.0)
    assert w[RiskLevel.HIGH] == 10.0 and w["critical"] == 30.0
    assert np.array_equal(RiskWeights.parse("0, 2, 2, 5, 100").as_array(), [0, 2, 2, 5, 100])  # ties are allowed


@pytest.mark.parametrize(
    "values, match",
    [
        ((0, 1, 3, 2, 30), "non-decreasing.*'high'=2"),
        ((-1, 1, 3, 10, 30), "'negligible' must be >= 0"),
        ((0, 1, float("nan"), 10, 30), "'medium' must be a finite number"),
        ((0, 1, 3, 10, float("inf")), "'critical' must be a finite number"),
        ((0, 1, 3, 10), "need 5 values"),
    ],
)
def test_weights_validation_names_the_bad_level(values, match):
    with pytest.raises(ConfigError, match=match):
        RiskWeights.from_sequence(values)


def test_weights_parse_rejects_text():
    with pytest.raises(ConfigError, match="comma-separated"):
        RiskWeights.parse("0,1,three,10,30")


# ----------------------------------------------------------------------------- label table


def test_shipped_table_covers_at_least_40_categories_and_every_level():
    t = LabelTable.load()
    assert len(t) >= 40
    assert {int(c.level) for c in t.categories} == {0, 1, 2, 3, 4}
    assert all(c.rationale for c in t.categories)


def test_glass_electronics_and_liquids_rank_above_cardboard_sponges_and_plastic():
    est = LabelTableEstimator()
    high = [
        "wine glass",
        "glass bottle",
        "drinking glass",
        "laptop",
        "phone",
        "tablet",
        "soda can",
        "milk carton",
        "cup of coffee",
    ]
    low = ["cardboard box", "sponge", "plastic bottle", "plastic cup", "plastic container", "foam block"]
    scene = make_scene([(f"o{i}", lbl, None, False) for i, lbl in enumerate(high + low)])
    rep = est.assess(scene)
    assert rep.fallbacks == ()
    lv = [int(a.level) for a in rep.assessments]
    assert min(lv[: len(high)]) > max(lv[len(high) :])
    assert all(a.source == "table" for a in rep.assessments)


@pytest.mark.parametrize(
    "label, category",
    [
        ("glass", "wine glass"),
        ("GLASS", "wine glass"),
        ("Wine Glasses", "wine glass"),
        ("wine_glass_02", "wine glass"),
        ("glass bottle", "glass bottle"),
        ("bottle of wine", "glass bottle"),
        ("red ceramic mug", "mug"),
        ("Cardboard Boxes", "cardboard box"),
        ("sponges", "sponge"),
        ("soda-can", "soda can"),
        ("cans", "soda can"),
        ("plastic water bottle", "plastic bottle"),
        ("potted plant", "plant pot"),
        ("smartphone", "phone"),
        ("notebook computer", "laptop"),
        ("notebook", "book"),
        ("knives", "knife"),
        ("bowls", "bowl"),
    ],
)
def test_label_matching_is_case_insensitive_with_synonyms_plurals_and_head_nouns(label, category):
    m = LabelTable.load().match(label)
    assert m is not None and m.category.name == category


def test_unknown_and_generic_labels_fall_back_to_the_configured_default():
    scene = make_scene(
        [
            ("a", "unknown", None, False),
            ("b", "object_3", None, False),
            ("c", "zorblax", None, False),
            ("d", "mug", None, False),
        ]
    )
    rep = LabelTableEstimator(default_level=RiskLevel.HIGH).assess(scene)
    assert rep.fallbacks == ("a", "b", "c")
    assert [int(a.level) for a in rep.assessments] == [3, 3, 3, 2]
    assert rep["a"].source == "default" and "no semantic label" in rep["a"].rationale
    assert "not in the label table" in rep["c"].rationale
    assert is_generic_label("segment 12") and is_generic_label("Object") and not is_generic_label("mug")
    assert LabelTableEstimator().assess(scene)["a"].level == RiskLevel.MEDIUM  # documented default


def test_estimators_satisfy_the_protocol():
    assert isinstance(LabelTableEstimator(), RiskEstimator)
    assert isinstance(ManualEstimator(), RiskEstimator)


def _table_doc(rows):
    return {"format": "casco-risk-labels", "version": 1, "category": rows}


def test_table_file_errors_name_the_entry(tmp_path):
    with pytest.raises(LabelTableError, match="'cup'.*also claimed by category 'mug'"):
        LabelTable.from_dict(
            _table_doc(
                [
                    {"name": "mug", "level": 2, "rationale": "r", "synonyms": ["cups"]},
                    {"name": "cup", "level": 1, "rationale": "r"},
                ]
            )
        )
    with pytest.raises(LabelTableError, match=r"category\[0\] 'vase'.level"):
        LabelTable.from_dict(_table_doc([{"name": "vase", "level": 9, "rationale": "r"}]))
    with pytest.raises(LabelTableError, match="unknown keys"):
        LabelTable.from_dict(_table_doc([{"name": "vase", "level": 3, "rationale": "r", "colour": "red"}]))
    bad = tmp_path / "t.toml"
    bad.write_text("format = 'casco-risk-labels'\nversion = [")
    with pytest.raises(LabelTableError, match="not valid TOML"):
        LabelTable.load(bad)
    good = tmp_path / "t.json"
    good.write_text(
        '{"format": "casco-risk-labels", "version": 1, "category": [{"name": "vase", "level": "high", "rationale": "glass"}]}'
    )
    assert LabelTable.load(good).match("Vases").category.level == RiskLevel.HIGH


# ----------------------------------------------------------------------------- manual estimator


def test_manual_estimator_reads_levels_and_errors_on_missing_names():
    scene = make_scene([("a", "mug", 1, False), ("b", "box", None, False), ("c", "vase", 4, True)])
    with pytest.raises(RiskNotAssessedError, match=r"\['b'\]"):
        ManualEstimator().assess(scene)
    rep = ManualEstimator(missing="default", default_level=0).assess(scene)
    assert [int(a.level) for a in rep.assessments] == [1, 0, 4]
    assert rep.fallbacks == ("b",)
    assert rep["a"].source == "manual" and rep["a"].rationale == "manual a"
    assert rep["c"].never_disturb
    with pytest.raises(ConfigError):
        ManualEstimator(missing="ignore")


# ----------------------------------------------------------------------------- reports and scenes


def test_apply_report_sets_levels_keeps_hard_constraints_and_round_trips_through_the_scene_file(tmp_path):
    scene = make_scene([("a", "laptop", None, False), ("b", "sponge", None, True), ("c", "unknown", None, False)])
    rep = LabelTableEstimator().assess(scene)
    out = apply_report(scene, rep)
    assert scene.objects[0].risk_level is None  # the input is not modified
    assert [o.risk_level for o in out.objects] == [4, 0, 2]
    assert [o.never_disturb for o in out.objects] == [False, True, False]  # a user's hard constraint is kept
    assert out.metadata["risk"]["fallbacks"] == ["c"] and out.metadata["risk"]["sources"]["a"] == "table"
    hard = apply_report(scene, rep, critical_never_disturb=True)
    assert never_disturb_mask(hard).tolist() == [True, True, False]
    save_scene(out, tmp_path / "s")
    back = load_scene(tmp_path / "s")
    assert [o.risk_level for o in back.objects] == [4, 0, 2]
    assert back.objects[0].risk_rationale == rep["a"].rationale
    assert ManualEstimator().assess(back).levels() == rep.levels()


def test_apply_report_rejects_a_report_for_another_scene():
    scene = make_scene([("a", "mug", None, False), ("b", "box", None, False)])
    rep = RiskReport("x", (ObjectAssessment("a", 1, "r", "manual"), ObjectAssessment("z", 1, "r", "manual")))
    with pytest.raises(RiskError, match=r"missing objects \['b'\], unknown objects \['z'\]"):
        apply_report(scene, rep)
    with pytest.raises(RiskError, match="unknown assessment source"):
        ObjectAssessment("a", 1, "r", "guess")
    with pytest.raises(ConfigError):
        ObjectAssessment("a", 7, "r", "manual")


def test_risks_vector_maps_levels_to_weights_and_names_unassessed_objects():
    scene = make_scene([("a", "mug", 0, False), ("b", "box", 2, False), ("c", "vase", 4, False)])
    assert risks_vector(scene).tolist() == [0.0, 3.0, 30.0]
    assert risks_vector(scene, RiskWeights(1, 2, 4, 8, 16)).tolist() == [1.0, 4.0, 16.0]
    with pytest.raises(RiskNotAssessedError, match=r"\['b'\]"):
        risks_vector(make_scene([("a", "mug", 0, False), ("b", "box", None, False)]))


def test_format_risk_table_lists_every_object_level_and_rationale():
    scene = make_scene([("glass_1", "wine glass", None, False), ("thing", "unknown", None, True)])
    rep = LabelTableEstimator().assess(scene)
    text = format_risk_table(scene, rep)
    lines = text.splitlines()
    row = next(ln for ln in lines if ln.startswith("glass_1"))
    assert "3 high" in row and "10" in row and "table" in row and "thin glass shatters" in row
    row = next(ln for ln in lines if ln.startswith("thing"))
    assert "2 medium" in row and "default" in row and "yes" in row
    assert "default level used for 1 object(s)" in lines[-1] and "thing" in lines[-1]
    assert "not assessed" in format_risk_table(scene)


def test_docs_list_every_shipped_category_with_its_level():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "risk.md").read_text()
    for c in LabelTable.load().categories:
        assert f"| {int(c.level)} {c.level.label} | {c.name} |" in doc, f"docs/risk.md misses category '{c.name}'"


def test_table_rationale_says_how_an_unusual_label_was_read():
    rep = LabelTableEstimator().assess(
        make_scene([("a", "Wine_Glasses_3", None, False), ("b", "tumbler", None, False)])
    )
    assert "read as" not in rep["a"].rationale
    assert rep["b"].rationale.endswith("(label 'tumbler' read as 'wine glass')")
