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
        "robot",
        planner_options,
        FrankaOptions(backend="pylibfranka", realtime="ignore"),
        module=fake_pylibfranka.make_module({"robot": arm}),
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
    # one object, read by what run_pipeline builds its Planner from and by the Franka backend
    assert cfg.pipeline.planner.rollout.robot is cfg.pipeline.robot and cfg.franka.robot is cfg.pipeline.robot
    assert _franka_forces(cfg.pipeline.planner) == ([90.0] * 3, [90.0] * 3)


def test_flag_overrides_the_file_and_default_is_off(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nforce_limit = 90\n")
    args = build_parser().parse_args(["plan", "scene.json", "--config", str(f), "--force-limit", "60"])
    cfg = _apply_common_flags(load_config(str(f)), args)
    assert cfg.pipeline.planner.rollout.robot.force_limit == 60.0 and cfg.franka.robot.force_limit == 60.0
    assert _franka_forces(cfg.pipeline.planner) == ([60.0] * 3, [60.0] * 3)
    default = _apply_common_flags(load_config(None), build_parser().parse_args(["plan", "scene.json"]))
    assert default.pipeline.planner.rollout.robot.force_limit is None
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
    # no copies: the rollouts, the executor and both backends read the one robot section
    assert all(x is p.robot for x in (p.planner.rollout.robot, p.executor.robot, cfg.sim.robot, cfg.franka.robot))
    assert p.robot.speed_factor == 0.3 and p.robot.settle_cap == 12.0
    flagged = cfg.set("robot.speed_factor", 0.2)  # a flag replaces the section, and every reader follows
    fp = flagged.pipeline
    assert all(x is fp.robot for x in (fp.planner.rollout.robot, fp.executor.robot, flagged.sim.robot))
    assert fp.executor.robot.speed_factor == 0.2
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


def test_the_real_robot_is_refused_without_a_force_limit_before_anything_opens(capsys):
    from casco_app.cli import main

    rc = main(["run", "--camera", "--robot", "franka", "--robot-ip", "127.0.0.1", "--rerun", "off"])
    err = capsys.readouterr().err
    assert rc == 2 and "--robot franka needs a force limit" in err and "--force-limit N" in err, err
    assert "Traceback" not in err and "calibration" not in err  # refused before the camera is opened


def test_the_franka_table_names_its_backend_choices(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[franka]\nbackend = "libfranka"\n')
    with pytest.raises(ConfigError, match=r"FrankaOptions.backend must be one of \('franky', 'pylibfranka'\)"):
        load_config(str(f))
    f.write_text('[franky]\nreflex_margin = 2.0\n[robot]\nmodel = "fr3"\n')
    cfg = load_config(str(f))
    assert cfg.franky.reflex_margin == 2.0 and cfg.franky.robot is cfg.pipeline.robot and cfg.franka.backend == "franky"
