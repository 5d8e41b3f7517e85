"""Boundaries of every numeric value of the configuration file, through ``load_config`` and the options' own checks.

For every int and float field of every section: a boolean, a string, NaN and infinities are refused
with an error naming ``[section].field``; an int field refuses 1.0; -0.0 reads as 0.0, and where a
field must be positive the section's validation refuses it like 0.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing

import pytest

from casco_app.run_config import RunConfig, load_config
from casco_robot.errors import CascoError, ConfigError
from casco_robot.robot_settings import RobotSettings
from execution.executor import ExecutorOptions
from planning.rollout import RolloutOptions
from planning.search import SearchOptions


def _sections() -> dict[str, object]:
    return RunConfig().all_tables()


def _numeric_fields() -> list[tuple[str, str, type]]:
    out = []
    for section, obj in _sections().items():
        hints = typing.get_type_hints(type(obj))
        for f in dataclasses.fields(obj):
            tp = hints[f.name]
            union = typing.get_origin(tp) in (typing.Union, types.UnionType)
            args = [a for a in typing.get_args(tp) if a is not type(None)] if union else []
            base = tp if tp in (int, float) else (args[0] if len(args) == 1 and args[0] in (int, float) else None)
            if base is not None:
                out.append((section, f.name, base))
    return out


NUMERIC = _numeric_fields()


def test_the_sections_have_the_numeric_fields_this_file_checks():
    names = {(s, f) for s, f, _ in NUMERIC}
    assert {
        ("planner.roadmap", "n_nodes"),
        ("planner.rollout", "contact_slack"),
        ("planner.search", "time_budget_s"),
        ("executor", "discrepancy_position"),
        ("executor", "max_replans"),
        ("pipeline", "frames"),
        ("target", "standoff"),
    } <= names
    assert len(NUMERIC) >= 40


def _load(tmp_path, section: str, text: str):
    f = tmp_path / "c.toml"
    f.write_text(f"[{section}]\n{text}\n")
    return load_config(str(f))


def _value(cfg: RunConfig, section: str, field: str):
    return getattr(cfg.all_tables()[section], field)


@pytest.mark.parametrize(
    "toml_value, problem",
    [
        ("true", "expected"),
        ("false", "expected"),
        ('"1"', "expected"),
        ("[1]", "expected"),
        ("{ a = 1 }", "expected"),
    ],
)
def test_non_numbers_are_refused_for_every_numeric_field(tmp_path, toml_value, problem):
    for section, field, _ in NUMERIC:
        with pytest.raises(ConfigError, match=rf"\[{section}\]\.{field}: .*{problem}"):
            _load(tmp_path, section, f"{field} = {toml_value}")


@pytest.mark.parametrize("toml_value", ["nan", "inf", "-inf", "+nan"])
def test_non_finite_numbers_are_refused_for_every_float_field(tmp_path, toml_value):
    for section, field, tp in NUMERIC:
        if tp is float:
            with pytest.raises(ConfigError, match=rf"\[{section}\]\.{field}: expected a finite number"):
                _load(tmp_path, section, f"{field} = {toml_value}")


def test_int_fields_refuse_floats_even_integral_ones(tmp_path):
    for section, field, tp in NUMERIC:
        if tp is int:
            for v in ("1.0", "4.0000001", "-0.0"):
                with pytest.raises(ConfigError, match=rf"\[{section}\]\.{field}: expected an integer"):
                    _load(tmp_path, section, f"{field} = {v}")


def test_minus_zero_reads_as_zero_and_ints_as_floats(tmp_path):
    for section, field, tp in NUMERIC:
        if tp is not float:
            continue
        for text, expected in (("-0.0", 0.0), ("3", 3.0)):
            try:
                cfg = _load(tmp_path, section, f"{field} = {text}")
            except ConfigError as e:  # refused by the options' own check, which must say which field
                assert field in str(e), (section, field, str(e))
                continue
            v = _value(cfg, section, field)
            assert type(v) is float and v == expected and math.copysign(1.0, v) == 1.0, (section, field, v)


# -- positive fields: -0.0 is 0 and is refused by the section's validation -----------------------------

POSITIVE = {
    "robot": [
        "speed_factor",
        "settle_window",
        "settle_cap",
        "settle_linear_speed",
        "settle_angular_speed",
        "settle_still_window",
        "settle_frame_motion",
    ],
    "planner.rollout": [
        "position_tolerance",
        "rotation_tolerance",
        "blocked_deviation",
        "sweep_resolution",
        "fall_drop",
    ],
    "planner.search": ["time_budget_s"],
    "executor": [
        "discrepancy_position",
        "discrepancy_rotation",
        "displacement_position",
        "displacement_rotation",
        "log_rate_hz",
        "start_tolerance",
    ],
}
NON_NEGATIVE = {
    "planner.rollout": ["free_deviation", "contact_slack", "shortcut_clearance", "snap_position", "snap_rotation"],
    "planner.search": ["lambda_length"],
}


def _validated(tmp_path, section: str, text: str):
    """load_config then the section's own validation (which the planner runs before using the options)."""
    cfg = _load(tmp_path, section, text)
    obj = cfg.all_tables()[section]
    obj.validate()
    return obj


@pytest.mark.parametrize("section, field", [(s, f) for s, fs in POSITIVE.items() for f in fs])
def test_positive_fields_refuse_zero_minus_zero_and_negatives(tmp_path, section, field):
    for v in ("0.0", "-0.0", "-1e-12"):
        with pytest.raises(CascoError, match=field):
            _validated(tmp_path, section, f"{field} = {v}")
    small = {  # above the snap thresholds; a settle cap no shorter than the settle window
        "planner.rollout": {"position_tolerance": 1e-3, "rotation_tolerance": 1e-2},
        "robot": {"settle_cap": 0.1},
    }.get(section, {}).get(field, 1e-6)
    assert getattr(_validated(tmp_path, section, f"{field} = {small!r}"), field) == small


@pytest.mark.parametrize("section, field", [(s, f) for s, fs in NON_NEGATIVE.items() for f in fs])
def test_non_negative_fields_take_zero_and_refuse_negatives(tmp_path, section, field):
    # a negative shortcut or shrink margin would make the contact-free shortcut / certain bound unsound
    with pytest.raises(CascoError, match=field):
        _validated(tmp_path, section, f"{field} = -1e-12")
    assert getattr(_validated(tmp_path, section, f"{field} = -0.0"), field) == 0.0


@pytest.mark.parametrize(
    "section, field, bad, edge",
    [
        ("robot", "speed_factor", "1.0000001", "1.0"),
        ("executor", "max_replans", "-1", "0"),
        ("planner.search", "batch_size", "0", "1"),
        ("planner.search", "frontier_cap", "0", "1"),
        ("planner.search", "mcr_label_limit", "0", "1"),
        ("planner.rollout", "check_interval", "0", "1"),
        ("planner.rollout", "workers", "0", "1"),
        ("planner.hypotheses", "members", "0", "1"),
        ("planner.hypotheses", "failure_share", "1.0", "0.0"),
        ("planner.hypotheses.error", "position_std", "-1e-9", "0.0"),
    ],
)
def test_range_edges(tmp_path, section, field, bad, edge):
    with pytest.raises(CascoError, match=field):
        _validated(tmp_path, section, f"{field} = {bad}")
    _validated(tmp_path, section, f"{field} = {edge}")


@pytest.mark.parametrize(
    "section, text, match",
    [
        ("planner.search", "heuristic = 'h_mcr'", "heuristic 'h_mcr' is not one of"),
        ("planner.search", "cost_mode = 'direct'", "cost_mode 'direct' is not one of"),
        ("planner.search", "heuristic = 1", r"\[planner\.search\]\.heuristic: expected a string"),
        ("planner.search", "simple_paths = 1", r"\[planner\.search\]\.simple_paths: expected true or false"),
        ("planner", "progress = 'yes'", r"\[planner\]\.progress: expected true or false"),
        ("planner.rollout", "shortcut = 0", r"\[planner\.rollout\]\.shortcut: expected true or false"),
        ("pipeline", "weights = [0, 1, 3, 10, true]", r"\[pipeline\]\.weights\[4\]: expected a number"),
        ("pipeline", "weights = [0, 1, 3, 10, nan]", r"\[pipeline\]\.weights\[4\]: expected a finite number"),
        (
            "planner.roadmap",
            "joint_weights = [1, 1, 1, 1, 1, 1, inf]",
            r"\[planner\.roadmap\]\.joint_weights\[6\]: expected a finite number",
        ),
    ],
)
def test_other_values_name_what_was_wrong(tmp_path, section, text, match):
    with pytest.raises(CascoError, match=match):
        _validated(tmp_path, section, text) if section in ("planner.search",) else _load(tmp_path, section, text)


# -- the same options built in code ------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("discrepancy_position", 0.0),
        ("discrepancy_position", math.inf),
        ("discrepancy_rotation", -1.0),
        ("displacement_position", None),
        ("displacement_rotation", math.nan),
        ("log_rate_hz", 0),
        ("start_tolerance", -0.0),
        ("max_replans", -1),
        ("max_replans", True),
        ("max_replans", 1.0),
    ],
)
def test_executor_options_refuse_boundary_values(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"ExecutorOptions\.{field}"):
        ExecutorOptions(**{field: value})


def test_executor_options_accept_their_edges():
    o = ExecutorOptions(robot=RobotSettings(speed_factor=1.0), max_replans=0, discrepancy_position=1e-9)
    assert o.robot.speed_factor == 1.0 and o.max_replans == 0


@pytest.mark.parametrize(
    "field, value",
    [
        ("batch_size", True),
        ("frontier_cap", True),
        ("mcr_label_limit", True),
        ("batch_size", 1.5),
        ("time_budget_s", -0.0),
        ("lambda_length", -1e-12),
        ("lambda_length", math.nan),
    ],
)
def test_search_options_refuse_boundary_values(field, value):
    with pytest.raises(ConfigError, match=field):
        SearchOptions(**{field: value}).validate()


@pytest.mark.parametrize(
    "field, value",
    [
        ("contact_slack", -1e-9),
        ("free_deviation", -1e-9),
        ("position_tolerance", math.nan),
    ],
)
def test_rollout_options_refuse_boundary_values(field, value):
    with pytest.raises(CascoError, match=field):
        RolloutOptions(**{field: value}).validate()


@pytest.mark.parametrize("value", [True, "0.5", math.nan, -0.0, 0.0, 1.0000001, math.inf])
def test_the_robot_sections_speed_factor_refuses_boundary_values(value: object) -> None:
    """The one speed factor (the rollouts' and the executor's) is checked once, in [robot]."""
    with pytest.raises(ConfigError, match=r"RobotSettings\.speed_factor must lie in \(0, 1\]"):
        RobotSettings(speed_factor=value)  # type: ignore[arg-type]


@pytest.mark.parametrize("field", ["settle_linear_speed", "settle_angular_speed", "settle_window", "settle_cap"])
def test_the_robot_sections_settle_rule_refuses_zero(field: str) -> None:
    with pytest.raises(ConfigError, match=rf"RobotSettings\.{field} must be > 0"):
        RobotSettings(**{field: 0.0})  # type: ignore[arg-type]


@pytest.mark.parametrize("value", [True, 0.0, -1.0, math.nan, math.inf, "90"])
def test_the_robot_sections_force_limit_refuses_boundary_values(value: object) -> None:
    with pytest.raises(ConfigError, match=r"RobotSettings\.force_limit must be a force > 0 N"):
        RobotSettings(force_limit=value)  # type: ignore[arg-type]
