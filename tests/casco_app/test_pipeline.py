"""The pipeline end to end through the CLI, in a small configuration (seed 2, 4 objects, 300-node roadmap: with seed 1 the soda can target has no plan on 300 nodes)."""

import json

import pytest

from casco_app.cli import main
from casco_robot.rerun_log import read_rrd_entities

SMALL = ["--seed", "2", "--objects", "4", "--nodes", "300", "--routes", "5", "--budget", "60", "--quiet"]


def test_demo_completes_prints_summary_and_logs_every_stage(tmp_path, capsys):
    rrd = tmp_path / "demo.rrd"
    plan = tmp_path / "plan.json"
    rc = main(
        ["demo", *SMALL, "--cache-dir", str(tmp_path / "cache"), "--rerun", "save", str(rrd), "--save-plan", str(plan)]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "execution: reached_goal" in out and "time per stage: perception" in out
    doc = json.loads(plan.read_text())
    assert doc["status"] == "optimal" and len(doc["path"]) >= 2
    ent = read_rrd_entities(rrd)
    assert "frame" in ent["/camera/color"] and "frame" in ent["/camera/depth"]
    assert any(e.startswith("/perception/segments/") and "frame" in tl for e, tl in ent.items())
    assert (
        "search" in ent["/search/states"]
        and "search" in ent["/search/rollouts"]
        and "search" in ent["/search/lower_bound"]
    )
    assert "/planning/roadmap" in ent and "/planning/routes" in ent and "/planning/path" in ent
    assert any(e.startswith("/world/robot/") and "time" in tl for e, tl in ent.items())
    assert "time" in ent["/execution/observed"] and "time" in ent["/execution/predicted"]
    # the demo observes through the simulated camera: tracked poses beside predicted ones, with their frame
    assert (
        "time" in ent["/execution/camera/color"]
        and "time" in ent["/execution/tracking/tracked"]
        and "time" in ent["/execution/tracking/predicted"]
    )
    assert {e.split("/")[3] for e in ent if e.startswith("/execution/tracked/")} == set(doc["objects"])
    logged = {e.split("/")[3] for e in ent if e.startswith("/world/objects/")}
    assert logged == set(doc["objects"]) and len(logged) >= 2  # every perceived object, with its risk-colored mesh


def test_recording_from_the_simulated_camera_replays_to_the_same_plan(tmp_path, capsys):
    cache = str(tmp_path / "cache")
    live = tmp_path / "live.json"
    assert main(["demo", *SMALL, "--cache-dir", cache, "--rerun", "off", "--save-plan", str(live)]) == 0
    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--seed", "2", "--objects", "4", "--out", str(rec)]) == 0
    replay = tmp_path / "replay.json"
    rc = main(
        ["run", "--recording", str(rec), *SMALL[4:], "--cache-dir", cache, "--plan-only", "--save-plan", str(replay)]
    )
    capsys.readouterr()
    assert rc == 0
    a, b = json.loads(live.read_text()), json.loads(replay.read_text())
    assert (
        a["path"] == b["path"]
        and a["cost"] == b["cost"]
        and a["direct"] == b["direct"]
        and a["cascade"] == b["cascade"]
    )
    assert a["objects"] == b["objects"]


def test_run_camera_without_a_camera_names_the_missing_device(capsys):
    rc = main(["run", "--camera", "--calibration", "extrinsics.json"])
    err = capsys.readouterr().err.strip()
    assert rc != 0
    assert len(err.splitlines()) == 1 and "no RealSense camera found" in err


def test_config_file_overrides_defaults_and_bad_keys_are_named(tmp_path, capsys):
    from casco_app.cli import load_config

    f = tmp_path / "c.toml"
    f.write_text(
        "[planner.roadmap]\nn_nodes = 250\n[planner.search]\nheuristic = 'zero'\n[executor]\nmax_replans = 1\n"
    )
    cfg = load_config(str(f))
    assert (
        cfg.pipeline.planner.roadmap.n_nodes == 250
        and cfg.pipeline.planner.search.heuristic == "zero"
        and cfg.pipeline.executor.max_replans == 1
    )
    f.write_text("[planner.roadmap]\nnodes = 250\n")
    assert main(["demo", "--config", str(f)]) == 2
    assert "[planner.roadmap]: unknown key(s) ['nodes']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert main(["config"]) == 0
    assert "[planner.search]" in capsys.readouterr().out
