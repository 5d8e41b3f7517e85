"""Smaller reliability items of issue 31: what the demo says it placed, recording manifests, empty
reports, commands that fail leaving folders behind."""

from __future__ import annotations

import json

import pytest

from casco_app import cli
from casco_app.cli import main
from casco_robot.errors import ConfigError
from casco_robot.jsondoc import check_writable_dir
from casco_robot.scenarios import shelf_instance, tabletop_instance
from casco_robot.scene_file import save_scene


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ----------------------------------------------------------------------------- demo --objects


def test_a_layout_that_cannot_hold_the_objects_asked_for_is_refused_naming_how_many_fit():
    with pytest.raises(ConfigError) as e:
        tabletop_instance(3, 60)
    msg = str(e.value)
    placed = int(msg.split("only ")[1].split(" ")[0])
    assert 0 < placed < 60 and "of the 60 objects" in msg and f"at most {placed}" in msg
    assert len(tabletop_instance(3, placed).objects) == placed  # and that many it does place
    with pytest.raises(ConfigError, match="shelf layout seed 0: only"):
        shelf_instance(0, 80)
    assert len(tabletop_instance(3).objects) >= 7  # the default count is the layout's own


def test_demo_with_more_objects_than_fit_is_one_line_before_it_claims_them(capsys):
    assert main(["demo", "--objects", "60", "--quiet"]) == 2
    cap = capsys.readouterr()
    assert "with 60 objects" not in cap.out
    line = _one_line(cap.err)
    assert line.startswith("casco-robot: error:") and "of the 60 objects" in line


# ----------------------------------------------------------------------------- recording manifests


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rec = tmp_path_factory.mktemp("rec") / "rec"
    assert main(["record", "--sim", "--objects", "2", "--out", str(rec)]) == 0
    return rec


def _edited(recording, tmp_path, edit):
    import shutil

    from perception.sources import RecordingSource

    copy = tmp_path / "rec"
    shutil.copytree(recording, copy)
    doc = json.loads((copy / "recording.json").read_text())
    edit(doc)
    (copy / "recording.json").write_text(json.dumps(doc))
    return lambda: RecordingSource(copy)


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (lambda d: d["frames"][0].update(color="../../etc/passwd"), "frames[0].color", "leaves the recording"),
        (lambda d: d["frames"][0].update(depth="/etc/hostname"), "frames[0].depth", "leaves the recording"),
        (lambda d: d["frames"][0].update(instances="../rec/../../x.png"), "frames[0].instances", "leaves"),
        (lambda d: d["intrinsics"].update(width=640.7), "intrinsics", "intrinsics.width"),
        (lambda d: d["intrinsics"].update(height="480"), "intrinsics", "intrinsics.height"),
        (lambda d: d["intrinsics"].update(fx=True), "intrinsics", "intrinsics.fx"),
    ],
)
def test_a_manifest_with_paths_outside_or_a_fractional_size_is_refused(recording, tmp_path, edit, field, words):
    from perception.sources import RecordingFormatError

    open_it = _edited(recording, tmp_path, edit)
    with pytest.raises(RecordingFormatError) as e:
        open_it()
    assert e.value.field == field and words in str(e.value), str(e.value)


def test_a_sibling_folder_with_the_recordings_name_as_prefix_is_outside(recording, tmp_path):
    from perception.sources import RecordingFormatError

    (tmp_path / "rec-other").mkdir()
    (tmp_path / "rec-other" / "c.png").write_bytes((recording / "color" / "000000.png").read_bytes())
    open_it = _edited(recording, tmp_path, lambda d: d["frames"][0].update(color="../rec-other/c.png"))
    with pytest.raises(RecordingFormatError, match="leaves the recording"):
        open_it()


# ----------------------------------------------------------------------------- bench --no-run --report


def test_a_report_of_no_records_is_one_line_and_creates_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    assert main(["bench", "--out", "empty", "--no-run", "--report"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("casco-robot bench: error:") and "no benchmark records" in line and "results.jsonl" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]  # no ./docs/


# ----------------------------------------------------------------------------- failing commands leave no folders


def test_plan_on_a_missing_scene_creates_no_cache_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "nonexistent", "--quiet"]) == 2
    assert "nonexistent" in _one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []  # no ./.casco-cache


def test_probing_a_folder_creates_nothing_but_still_refuses(tmp_path):
    check_writable_dir(tmp_path / "a" / "b")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "f").write_text("x")
    with pytest.raises(cli.OutputError, match="is a file"):
        check_writable_dir(tmp_path / "f" / "sub")


def test_record_and_risk_save_still_create_their_folders(tmp_path, capsys):
    rec = tmp_path / "a" / "b" / "rec"
    assert main(["record", "--sim", "--objects", "2", "--out", str(rec)]) == 0
    assert (rec / "recording.json").is_file()
    scene = save_scene(tabletop_instance(0, 3), tmp_path / "scene")
    out = tmp_path / "new" / "deeper" / "assessed"
    assert main(["risk", str(scene), "--save", str(out)]) == 0
    assert (out / "scene.json").is_file()


# ----------------------------------------------------------------------------- --version


def test_version_names_the_package_and_the_physics_it_runs_on(capsys):
    import platform
    from importlib import metadata

    import mujoco

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"casco-robot {metadata.version('casco-robot')} (")
    assert f"mujoco {mujoco.__version__}" in out and f"Python {platform.python_version()}" in out
    assert len(out.splitlines()) == 1


# ----------------------------------------------------------------------------- --report FILE in bench and calibrate


@pytest.mark.parametrize(
    "argv, path",
    [
        ([], "docs/benchmarks.md"),
        (["--report"], "docs/benchmarks.md"),
        (["--no-run"], "docs/benchmarks.md"),
        (["--report", "out/r.md"], "out/r.md"),  # the file, as calibrate --report FILE
        (["--report", "out/r.md", "--no-run"], "out/r.md"),
    ],
)
def test_bench_report_takes_the_reports_file_like_calibrate(argv, path):
    from pathlib import Path

    from experiments.cli import _parser, report_path

    a = _parser().parse_args(argv)
    assert report_path(a) == Path(path)
    assert bool(a.report) == ("--report" in argv)  # writing a report is still asked by --report alone


def test_the_old_report_path_spelling_still_works_with_one_warning_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    assert main(["bench", "--out", "empty", "--no-run", "--report", "--report-path", "r.md"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 2 and "Traceback" not in "".join(err), err
    assert err[0].startswith("casco-robot: warning: --report-path is deprecated; use --report r.md"), err
    assert "no benchmark records" in err[1]  # the run it asked for went on to the report


def test_two_report_files_are_refused_before_anything_is_created(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--out", "new", "--no-run", "--report", "a.md", "--report-path", "b.md"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "name two files" in line and "a.md" in line and "b.md" in line
    assert list(tmp_path.iterdir()) == []
