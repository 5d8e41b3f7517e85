"""One force limit for the planner's transition model and the Franka's collision reflexes (issue 16)."""

import pytest

from casco_app.cli import _apply_common_flags, build_parser, load_config, main
from casco_app.pipeline import franka_factory
from casco_robot.errors import ConfigError
from execution.franka_backend import FrankaOptions
from tests.execution import fake_pylibfranka
from tests.execution.helpers import vertex_configs


def _franka_forces(planner_options):
    """Cartesian force thresholds (lower, upper) the Franka backend built for ``planner_options`` sets."""
    arm = fake_pylibfranka.FakeArm(vertex_configs()[0])
    make = franka_factory(
        "robot", planner_options, FrankaOptions(realtime="ignore"), module=fake_pylibfranka.make_module({"robot": arm})
    )
    make(None)
    if arm.collision_thresholds is None:
        return None
    _, _, lower_f, upper_f = arm.collision_thresholds
    return lower_f[:3], upper_f[:3]


def test_config_key_reaches_the_planner_and_the_franka(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nforce_limit = 90\n")
    cfg = _apply_common_flags(
        load_config(str(f)), build_parser().parse_args(["plan", "scene.json", "--config", str(f)])
    )
    assert cfg.pipeline.robot.force_limit == 90.0
    assert cfg.pipeline.planner.rollout.force_limit == 90.0  # what run_pipeline builds its Planner from
    assert cfg.franka.force_limit == 90.0
    assert _franka_forces(cfg.pipeline.planner) == ([90.0] * 3, [90.0] * 3)


def test_flag_overrides_the_file_and_default_is_off(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nforce_limit = 90\n")
    args = build_parser().parse_args(["plan", "scene.json", "--config", str(f), "--force-limit", "60"])
    cfg = _apply_common_flags(load_config(str(f)), args)
    assert cfg.pipeline.planner.rollout.force_limit == 60.0 and cfg.franka.force_limit == 60.0
    assert _franka_forces(cfg.pipeline.planner) == ([60.0] * 3, [60.0] * 3)
    default = _apply_common_flags(load_config(None), build_parser().parse_args(["plan", "scene.json"]))
    assert default.pipeline.planner.rollout.force_limit is None
    assert _franka_forces(default.pipeline.planner) is None  # off: the robot keeps its own thresholds


def test_bad_force_limits_are_named(tmp_path, capsys):
    args = build_parser().parse_args(["plan", "scene.json", "--force-limit", "0"])
    with pytest.raises(ConfigError, match=r"--force-limit: .*force_limit must be a force > 0 N"):
        _apply_common_flags(load_config(None), args)
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nforce_limit = -5\n")
    with pytest.raises(ConfigError, match=r"\[robot\] RobotSettings.force_limit must be a force > 0 N .*got -5"):
        load_config(str(f))


def test_the_robot_section_alone_sets_what_planner_executor_and_backends_share(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nspeed_factor = 0.3\nsettle_cap = 12.0\n")
    cfg = load_config(str(f))
    p = cfg.pipeline
    assert p.planner.rollout.speed_factor == 0.3 and p.executor.speed_factor == 0.3  # one speed for both
    assert p.planner.rollout.settle_cap == 12.0 and cfg.sim.settle_time == 12.0
    for table, key in (("planner.rollout", "speed_factor"), ("executor", "speed_factor"), ("sim", "settle_time")):
        f.write_text(f"[{table}]\n{key} = 0.3\n")
        with pytest.raises(ConfigError, match=rf"\[{table}\] {key}: set it as \[robot\]"):
            load_config(str(f))


def test_config_command_shows_the_robot_section_once(capsys):
    assert main(["config"]) == 0
    out = capsys.readouterr().out
    robot = out.split("[robot]\n")[1].split("\n[")[0]
    assert "# force_limit = (unset)" in robot and "speed_factor = 0.5" in robot
    assert out.count("speed_factor") == 1 and out.count("force_limit") == 1
