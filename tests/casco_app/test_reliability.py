"""Reliability of the command line (issue 19): interrupts, unwritable outputs, meaningless values,
impossible scenes, edited caches, exit codes and file modes.

Every failure must be one line naming the bad thing, with the exit code of the README's
convention (0 done, 1 negative outcome, 2 bad input or environment, 130 interrupted), and must
leave any previous output file as it was.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from casco_app import cli
from casco_app.cli import main
from casco_robot.errors import ImplausibleSceneError, OutputError
from casco_robot.jsondoc import atomic_output, check_writable, write_json_atomic, write_text_atomic
from casco_robot.plausibility import check_plausible, penetrations
from casco_robot.scene import Pose
from casco_robot.scene_file import save_scene

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--seed", "1", "--objects", "3", "--nodes", "200", "--routes", "3", "--budget", "60", "--quiet"]


def one_line_error(err: str, *needles: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def a_file(tmp_path) -> Path:
    """A regular file, to be used where a folder is expected."""
    f = tmp_path / "not-a-folder"
    f.write_text("x")
    return f


@pytest.fixture
def no_world(monkeypatch):
    """Fail the test if a command starts its long computation (scene generation, perception)."""

    def boom(*a, **k):
        raise AssertionError("the output check must come before the computation")

    monkeypatch.setattr(cli, "demo_world", boom)


# ----------------------------------------------------------------------------- atomic outputs and modes


def test_an_interrupted_write_leaves_the_previous_file_and_no_temporary(tmp_path):
    f = tmp_path / "plan.json"
    write_json_atomic(f, {"good": 1})
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(f) as tmp:
            tmp.write_text('{"trunc')
            raise KeyboardInterrupt
    assert json.loads(f.read_text()) == {"good": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]


def test_outputs_get_the_users_umask_not_0600_or_0700(tmp_path):
    from casco_robot.scenarios import tabletop_instance
    from perception.simcamera import SimulatedCamera, SimulatedSource
    from perception.sources import Recorder

    old = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        scene_dir = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
        scene = tabletop_instance(0, 3)
        with Recorder(tmp_path / "rec") as rec:
            rec.record(SimulatedSource(SimulatedCamera(seed=0), scene, n_frames=1), max_frames=1)
    finally:
        os.umask(old)
    mode = lambda p: p.stat().st_mode & 0o777  # noqa: E731
    assert mode(tmp_path / "a.txt") == 0o640
    assert mode(scene_dir) == 0o750 and mode(scene_dir / "scene.json") == 0o640
    assert mode(tmp_path / "rec" / "recording.json") == 0o640
    assert mode(tmp_path / "rec" / "color" / "000000.png") == 0o640


def test_a_rerun_recording_replaces_the_previous_file_only_when_complete(tmp_path):
    from casco_robot.rerun_log import RerunLog, RerunTarget, read_rrd_entities

    rrd = tmp_path / "demo.rrd"
    rrd.write_bytes(b"previous good recording")
    log = RerunLog(RerunTarget("save", str(rrd)))
    log.at_frame(0)
    log.rec.log("/probe", log.rr.Points3D([[0.0, 0.0, 0.0]]))
    log.abort()  # what an interrupted run does
    assert rrd.read_bytes() == b"previous good recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.rrd"]
    with RerunLog(RerunTarget("save", str(rrd))) as log:
        log.at_frame(0)
        log.rec.log("/probe", log.rr.Points3D([[0.0, 0.0, 0.0]]))
    assert "/probe" in read_rrd_entities(rrd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.rrd"]


def _sigint_after(cmd: list[str], cwd: Path, marker: str, delay: float, timeout: float = 240.0):
    """Run ``cmd``, send SIGINT ``delay`` s after ``marker`` appears on stdout; (code, stdout, stderr)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # a background job would ignore SIGINT
    out = []
    t0 = time.monotonic()
    for line in p.stdout:
        out.append(line)
        if marker in line:
            break
        assert time.monotonic() - t0 < timeout
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    rest, err = p.communicate(timeout=timeout)
    return p.returncode, "".join(out) + rest, err


def test_ctrl_c_in_demo_keeps_the_previous_recording_prints_one_line_and_exits_130(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "demo.rrd").write_bytes(b"previous good recording")
    cmd = [sys.executable, "-m", "casco_app.cli", "demo", *SMALL, "--cache-dir", str(tmp_path / "cache")]
    code, stdout, stderr = _sigint_after(cmd, tmp_path, "demo: tabletop scene", delay=1.0)
    assert code == 130, (stdout, stderr)
    one_line_error(stderr, "interrupted")
    assert (out / "demo.rrd").read_bytes() == b"previous good recording"
    assert sorted(p.name for p in out.iterdir()) == ["demo.rrd"]  # no temporary left behind


def test_a_ctrl_c_that_a_library_swallows_still_ends_the_command_with_130(monkeypatch, capsys):
    def swallowing_command(args):  # what trimesh's `except BaseException` around optional imports does
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
        except BaseException:
            pass
        return 0

    monkeypatch.setattr(cli, "_cmd_config", swallowing_command)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # pytest as a background job ignores it
    try:
        assert main(["config"]) == 130
        one_line_error(capsys.readouterr().err, "interrupted")
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # main restores the handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_swallowed_ctrl_c_commits_no_recording(tmp_path, monkeypatch):
    from casco_robot.rerun_log import RerunLog, RerunTarget

    rrd = tmp_path / "demo.rrd"
    rrd.write_bytes(b"previous good recording")
    log = RerunLog(RerunTarget("save", str(rrd)))
    monkeypatch.setattr(cli._Interrupt, "seen", True)
    with pytest.raises(KeyboardInterrupt):
        cli._finish(object(), log, str(rrd), str(tmp_path / "plan.json"))
    assert rrd.read_bytes() == b"previous good recording" and sorted(p.name for p in tmp_path.iterdir()) == ["demo.rrd"]


# ----------------------------------------------------------------------------- unwritable outputs


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["demo", "--save-plan", "{f}/plan.json"], "plan.json"),
        (["demo", "--rerun", "save", "{f}/demo.rrd"], "demo.rrd"),
        (["record", "--sim", "--out", "{f}/rec"], "rec"),
        (["record", "--sim", "--out", "{f}"], "not-a-folder"),
        (["scene", "export", "missing-scene", "--mjcf", "{f}/x.xml"], "x.xml"),
    ],
)
def test_an_output_under_a_file_is_one_line_before_any_computation(argv, needle, a_file, no_world, capsys):
    rc = main([a.format(f=a_file) for a in argv])
    line = one_line_error(capsys.readouterr().err, "cannot", needle)
    assert rc == 2 and "is a file" in line


def test_delegated_commands_report_unwritable_outputs_in_one_line(tmp_path, a_file, capsys):
    from casco_robot.scenarios import tabletop_instance

    scene = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
    for argv, prefix in (
        (["risk", str(scene), "--save", str(a_file / "out")], "casco-robot risk: error:"),
        (["risk", str(scene), "--estimator", "vlm", "--cache", str(a_file / "c.json")], "casco-robot risk: error:"),
        (
            ["calibrate", "--from-dir", str(tmp_path), "--setup", "eye-to-hand", "--out", str(a_file / "e.json")],
            "casco-robot calibrate: error:",
        ),
        (["bench", "--no-run", "--out", str(a_file / "b")], "casco-robot bench: error:"),
    ):
        rc = main(argv)
        line = one_line_error(capsys.readouterr().err, "not-a-folder")
        assert rc == 2 and line.startswith(prefix), (argv, line)


def test_a_read_only_folder_is_reported_before_any_computation(tmp_path, monkeypatch, no_world, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:  # root writes through permission bits: let the OS refuse as a read-only mount would
        import tempfile

        real = tempfile.mkstemp

        def refuse(*a, dir=None, **k):
            if dir is not None and Path(dir) == ro:
                raise PermissionError(13, "Permission denied")
            return real(*a, dir=dir, **k)

        monkeypatch.setattr(tempfile, "mkstemp", refuse)
    else:
        ro.chmod(0o555)
    rc = main(["demo", "--save-plan", str(ro / "plan.json")])
    one_line_error(capsys.readouterr().err, "cannot write", "plan.json", "not writable")
    assert rc == 2
    with pytest.raises(OutputError, match="not writable"):
        write_text_atomic(ro / "x.txt", "x")


def test_an_unwritable_cache_dir_warns_and_plans_without_the_cache(a_file, capsys):
    args = cli.build_parser().parse_args(["plan", "scene", "--cache-dir", str(a_file)])
    cfg = cli._apply_common_flags(cli.load_config(None), args)
    assert cfg.pipeline.planner.cache_dir is None
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("casco-robot: warning:") and "without the roadmap cache" in err


def test_run_prints_its_summary_before_failing_to_save_the_plan(tmp_path, a_file, monkeypatch, capsys):
    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--seed", "2", "--objects", "3", "--out", str(rec)]) == 0
    monkeypatch.setattr(cli, "_check_outputs", lambda *p: None)  # the folder turns unwritable during planning
    rc = main(
        [
            "run",
            "--recording",
            str(rec),
            *SMALL[4:],
            "--routes",  # seed 2's 3 routes all push the target (target_displaced): 8 hold one that does not
            "8",
            "--cache-dir",
            str(tmp_path / "cache"),
            "--plan-only",
            "--save-plan",
            str(a_file / "plan.json"),
        ]
    )
    cap = capsys.readouterr()
    assert rc == 2
    assert "plan: " in cap.out and "planned risk" in cap.out  # the result is not lost
    one_line_error(cap.err, "cannot write", "plan.json")


def test_check_writable_creates_missing_folders_and_refuses_a_folder(tmp_path):
    assert check_writable(tmp_path / "a" / "b" / "c.json") == tmp_path / "a" / "b" / "c.json"
    assert (tmp_path / "a" / "b").is_dir() and not list((tmp_path / "a" / "b").iterdir())
    with pytest.raises(OutputError, match="it is a folder"):
        check_writable(tmp_path / "a")


# ----------------------------------------------------------------------------- meaningless values


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["demo", "--nodes", "0"], "--nodes"),
        (["demo", "--routes", "0"], "--routes"),
        (["demo", "--hypotheses", "0"], "--hypotheses"),
        (["demo", "--objects", "0"], "--objects"),
        (["demo", "--objects", "-3"], "--objects"),
        (["demo", "--seed", "-1"], "--seed"),
        (["demo", "--budget", "0"], "--budget"),
        (["plan", "scene", "--routes", "-1"], "--routes"),
        (["record", "--sim", "--out", "{t}/r", "--frames", "0"], "--frames"),
        (["record", "--sim", "--out", "{t}/r", "--objects", "0"], "--objects"),
        (["run", "--recording", "{t}/r", "--frames", "0"], "--frames"),
    ],
)
def test_meaningless_flag_values_are_refused_naming_the_flag(argv, needle, tmp_path, no_world, capsys):
    rc = main([a.format(t=tmp_path) for a in argv])
    one_line_error(capsys.readouterr().err, needle)
    assert rc == 2


@pytest.mark.parametrize(
    "toml, needle",
    [
        ("[demo]\nobjects = 0\n", "[demo] objects"),
        ("[demo]\nobjects = -2\n", "[demo] objects"),
        ("[planner.roadmap]\nn_routes = 0\n", "[planner.roadmap] n_routes"),
        ("[planner.roadmap]\nn_nodes = 0\n", "[planner.roadmap] n_nodes"),
        ("[planner.search]\ntime_budget_s = -1.0\n", "[planner.search] time_budget_s"),
        ("[pipeline]\nframes = 0\n", "[pipeline] frames"),
    ],
)
def test_meaningless_config_values_name_the_file_and_section(toml, needle, tmp_path, no_world, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(toml)
    rc = main(["demo", "--config", str(f)])
    one_line_error(capsys.readouterr().err, str(f), needle)
    assert rc == 2


def test_more_frames_than_the_recording_has_is_refused(tmp_path, capsys):
    rec = tmp_path / "rec"
    assert main(["record", "--sim", "--objects", "2", "--frames", "2", "--out", str(rec)]) == 0
    capsys.readouterr()
    rc = main(["run", "--recording", str(rec), "--frames", "5", "--plan-only"])
    one_line_error(capsys.readouterr().err, "--frames 5", "only 2 frame(s)")
    assert rc == 2


# ----------------------------------------------------------------------------- impossible scenes


def _scene():
    from casco_robot.scenarios import tabletop_instance

    return tabletop_instance(0, 3)


def _moved(scene, i: int, dz: float = 0.0, to=None):
    o = scene.objects[i]
    p = np.array(to if to is not None else o.pose.position, float) + [0.0, 0.0, dz]
    objs = list(scene.objects)
    objs[i] = replace(o, pose=Pose.of(p, o.pose.quaternion))
    return replace(scene, objects=objs)


def test_a_generated_scene_is_plausible():
    assert penetrations(_scene()) == []


def test_an_object_11_cm_into_the_table_is_refused_naming_it_and_the_depth():
    s = _scene()
    bad = _moved(s, 1, dz=-0.11)
    found = penetrations(bad)
    assert found[0].a == s.objects[1].name and found[0].b == "table"
    assert found[0].depth > 0.02  # the shortest way out (through the table's underside), not contact jitter
    assert found[0].below_top == pytest.approx(0.11, abs=2e-3)  # what the user did: 11 cm down into it
    with pytest.raises(ImplausibleSceneError) as e:
        check_plausible(bad)
    msg = str(e.value)
    assert f"'{s.objects[1].name}'" in msg and "'table'" in msg and "11.0 cm below the top" in msg


def test_two_overlapping_objects_are_refused_naming_both():
    s = _scene()
    bad = _moved(s, 2, to=s.objects[1].pose.position)
    with pytest.raises(ImplausibleSceneError) as e:
        check_plausible(bad)
    msg = str(e.value)
    assert s.objects[1].name in msg and s.objects[2].name in msg


def test_a_shallow_overlap_warns_and_is_planned():
    s = _scene()
    shallow = _moved(s, 1, dz=-0.004)
    seen = []
    found = check_plausible(shallow, warn=seen.append)
    assert len(found) == 1 and 0.003 < found[0].depth < 0.006
    assert len(seen) == 1 and s.objects[1].name in seen[0] and "0.4 cm into 'table'" in seen[0]


def test_plan_refuses_an_impossible_scene_file_in_one_line(tmp_path, capsys):
    s = _scene()
    d = save_scene(_moved(s, 1, dz=-0.11), tmp_path / "sunk")
    rc = main(["plan", str(d), "--quiet", "--cache-dir", str(tmp_path / "cache")])
    one_line_error(capsys.readouterr().err, "physically impossible", s.objects[1].name, "table")
    assert rc == 2
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())  # refused before the roadmap


# ----------------------------------------------------------------------------- cache digests


def test_a_decomposition_cache_entry_with_edited_geometry_is_recomputed(tmp_path, monkeypatch):
    from perception import decomposition as dec

    box = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) * 0.05
    import trimesh

    hull = trimesh.Trimesh(box, process=False).convex_hull
    v, f = np.asarray(hull.vertices), np.asarray(hull.faces)
    fresh = [dec.convex_hull_part(v)]
    calls = []
    monkeypatch.setattr(dec, "run_coacd_subprocess", lambda *a, **k: calls.append(1) or fresh)
    opts = dec.DecompositionOptions(cache_dir=tmp_path, timeout=5.0)
    parts, info = dec.convex_parts(v, f, opts)
    assert info.source == "coacd" and len(calls) == 1
    parts, info = dec.convex_parts(v, f, opts)
    assert info.source == "cache" and len(calls) == 1
    entry = tmp_path / f"{dec.mesh_key(v, f, opts.params)}.json"
    doc = json.loads(entry.read_text())
    doc["parts"][0]["vertices"][0] = [9.0, 9.0, 9.0]  # valid JSON, different geometry
    entry.write_text(json.dumps(doc))
    with pytest.warns(dec.DecompositionCacheWarning, match="do not match its digest"):
        parts, info = dec.convex_parts(v, f, opts)
    assert info.source == "coacd" and len(calls) == 2
    assert np.abs(parts[0][0]).max() < 0.1  # the edited vertex was not served
    assert dec.convex_parts(v, f, opts)[1].source == "cache"  # and the entry was rewritten
    other = dec.mesh_key(v * 2, f, opts.params)  # an entry copied under another mesh's name is stale
    (tmp_path / f"{other}.json").write_text(entry.read_text())
    with pytest.warns(dec.DecompositionCacheWarning, match="stale"):
        dec.convex_parts(v * 2, f, opts)


def test_a_hand_edited_risk_cache_level_is_not_served(tmp_path):
    from risk.cache import AssessmentCache, CachedAssessment, RiskCacheWarning
    from risk.levels import RiskLevel

    c = AssessmentCache()
    c.put("k1", CachedAssessment(RiskLevel(3), "glass breaks", "m", "wine glass", "g"))
    c.put("k2", CachedAssessment(RiskLevel(1), "plastic", "m", "cup", "c"))
    path = c.save(tmp_path / "risk.json")
    back = AssessmentCache.load(path)
    assert back.get("k1").level == 3 and back.get("k2").level == 1
    doc = json.loads(path.read_text())
    doc["entries"]["k1"]["level"] = 0  # "the VLM said negligible"
    path.write_text(json.dumps(doc))
    with pytest.warns(RiskCacheWarning, match="g \\(level 0\\)"):
        back = AssessmentCache.load(path)
    assert "k1" not in back and back.get("k2").level == 1  # asked again, not trusted


# ----------------------------------------------------------------------------- exit codes


def test_every_command_uses_2_for_bad_input(tmp_path, capsys):
    missing = str(tmp_path / "nope")
    for argv, prefix in (
        (["risk", missing], "casco-robot risk: error:"),
        (["plan", missing], "casco-robot: error:"),
        (["scene", "export", missing, "--mjcf", str(tmp_path / "x.xml")], "casco-robot: error:"),
        (
            ["calibrate", "--from-dir", missing, "--setup", "eye-to-hand", "--out", str(tmp_path / "e.json")],
            "casco-robot calibrate: error:",
        ),
        (["bench", "--no-run", "--methods", "nope", "--out", str(tmp_path / "b")], "casco-robot bench: error:"),
    ):
        rc = main(argv)
        line = one_line_error(capsys.readouterr().err)
        assert rc == 2, (argv, line)
        assert line.startswith(prefix), line
    with pytest.raises(SystemExit) as e:  # usage errors: argparse's 2
        main(["demo", "--nodes", "many"])
    assert e.value.code == 2
