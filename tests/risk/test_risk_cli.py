"""``casco-robot risk SCENE`` (risk.cli.risk_main) with the offline estimators."""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.scene import Goal, MovableObject, Pose, Scene, Shape
from casco_robot.scene_file import load_scene, save_scene
from risk.cli import risk_main


def scene_dir(tmp_path, specs):
    objs = [
        MovableObject(
            n,
            lbl,
            [Shape.box((0.03, 0.03, 0.05))],
            Pose.of((0.4 + 0.1 * i, 0.0, 0.05)),
            0.2,
            risk_level=lv,
            crop=np.full((4, 4, 3), 40 * i, np.uint8),
        )
        for i, (n, lbl, lv) in enumerate(specs)
    ]
    return save_scene(Scene("cli-test", [], objs, (0.0,) * 7, Goal.joints([0.0] * 7)), tmp_path / "scene")


def test_table_estimator_prints_levels_and_saves_them(tmp_path, capsys):
    path = scene_dir(
        tmp_path, [("wine", "wine glass", None), ("box", "cardboard box", None), ("blob", "unknown", None)]
    )
    assert risk_main([str(path), "--default-level", "low"]) == 0
    out = capsys.readouterr().out
    assert "estimator: table" in out
    assert any(ln.startswith("wine") and "3 high" in ln for ln in out.splitlines())
    assert any(ln.startswith("box") and "0 negligible" in ln for ln in out.splitlines())
    assert any(ln.startswith("blob") and "1 low" in ln and "default" in ln for ln in out.splitlines())
    assert load_scene(path).objects[0].risk_level is None  # printing does not write

    assert risk_main([str(path), "--save", "--weights", "0,1,2,5,20"]) == 0
    out = capsys.readouterr().out
    assert "saved assessed scene" in out and any(ln.startswith("wine") and " 5 " in ln for ln in out.splitlines())
    assert [o.risk_level for o in load_scene(path).objects] == [3, 0, 2]


def test_manual_estimator_errors_name_missing_objects(tmp_path, capsys):
    path = scene_dir(tmp_path, [("a", "mug", 2), ("b", "vase", None)])
    assert risk_main([str(path), "--estimator", "manual"]) == 2
    assert "['b']" in capsys.readouterr().err
    assert risk_main([str(path), "--estimator", "manual", "--missing", "default", "--save", str(tmp_path / "out")]) == 0
    assert [o.risk_level for o in load_scene(tmp_path / "out").objects] == [2, 2]


def test_bad_options_are_reported_not_raised(tmp_path, capsys):
    path = scene_dir(tmp_path, [("a", "mug", None)])
    assert risk_main([str(path), "--weights", "0,1,3,2,30"]) == 2
    assert "non-decreasing" in capsys.readouterr().err
    assert risk_main([str(path), "--default-level", "9"]) == 2
    assert "valid levels" in capsys.readouterr().err
    assert risk_main([str(tmp_path / "nope")]) == 2
    assert "no such scene file" in capsys.readouterr().err
    assert risk_main([str(path), "--estimator", "vlm"]) == 2  # no endpoint configured
    assert "CASCO_VLM_BASE_URL" in capsys.readouterr().err


def test_chain_keeps_manual_levels_and_fills_the_rest_from_the_table(tmp_path, capsys):
    path = scene_dir(tmp_path, [("a", "wine glass", 0), ("b", "laptop", None), ("c", "unknown", None)])
    assert risk_main([str(path), "--estimator", "manual,table", "--save"]) == 0
    out = capsys.readouterr().out
    assert "estimator: manual+table" in out
    assert [o.risk_level for o in load_scene(path).objects] == [0, 4, 2]
    assert load_scene(path).metadata["risk"]["sources"] == {"a": "manual", "b": "table", "c": "default"}
    with pytest.raises(SystemExit) as ei:  # argparse usage error
        risk_main([str(path), "--estimator", "table,guess"])
    assert ei.value.code == 2 and "invalid estimator 'table,guess'" in capsys.readouterr().err
