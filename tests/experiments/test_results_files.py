"""The benchmark's results files under a full disk, garbage at their end and two drivers (issue 31)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from casco_app.cli import main
from casco_robot.errors import OutputError
from experiments import records, runner
from experiments.records import ResultsFileWarning, ResultsLock
from experiments.report import read_records
from experiments.runner import BenchConfig, ResultsWriter, load_done, pending_jobs
from tests.os_stand_in import full_disk_write, os_with

ROOT = Path(__file__).resolve().parents[2]
CFG = BenchConfig(n_nodes=150, n_routes=3, budget_s=10)


def rec(method: str, instance: int = 0, **extra) -> dict:
    return dict(family="tabletop", instance=instance, method=method, config=CFG.name, done=True, **extra)


def write_lines(path: Path, *docs: dict, tail: bytes = b"") -> bytes:
    data = b"".join(json.dumps(d, sort_keys=True).encode() + b"\n" for d in docs) + tail
    path.write_bytes(data)
    return data


def full_disk_after(monkeypatch, free: int) -> None:
    """The device takes ``free`` more bytes: an os.write writes what fits, then fails with ENOSPC."""
    proxy = os_with(write=full_disk_write([free]))
    for module in (runner, records):
        monkeypatch.setattr(module, "os", proxy)


# ----------------------------------------------------------------------------- a record whole or not at all


def test_a_record_that_does_not_fit_is_not_appended_and_the_error_names_the_file(tmp_path, monkeypatch):
    out = tmp_path / "results.jsonl"
    before = write_lines(out, rec("collision_free"))
    full_disk_after(monkeypatch, free=30)  # a third of the next line fits
    with pytest.raises(OutputError) as e:
        runner._append(str(out), rec("shortest_soft", note="x" * 80))
    assert str(out) in str(e.value) and "No space left on device" in str(e.value)
    assert out.read_bytes() == before  # truncated back: no cut-off line
    monkeypatch.undo()
    assert set(load_done(out)) == {("tabletop", 0, "collision_free", CFG.name)}


def test_an_interrupt_keeps_a_whole_line_and_takes_back_a_part_written_one(tmp_path, monkeypatch):
    """Ctrl-C while the finished line is being synced (slow on a busy disk) keeps it: the record is whole and
    its run need not be redone. Ctrl-C between two writes of one line takes the part back."""
    out = tmp_path / "results.jsonl"
    before = write_lines(out, rec("collision_free"))

    def interrupted_sync(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(records, "os", os_with(fsync=interrupted_sync))
    with pytest.raises(KeyboardInterrupt):
        records.append_record(out, rec("shortest_soft"))
    monkeypatch.undo()
    assert set(load_done(out)) == {("tabletop", 0, k, CFG.name) for k in ("collision_free", "shortest_soft")}

    out.write_bytes(before)
    calls = [0]

    def half_then_interrupt(fd, data):
        calls[0] += 1
        if calls[0] > 1:
            raise KeyboardInterrupt
        return os.write(fd, bytes(data[:10]))

    monkeypatch.setattr(records, "os", os_with(write=half_then_interrupt))
    with pytest.raises(KeyboardInterrupt):
        records.append_record(out, rec("uniform_mcr"))
    monkeypatch.undo()
    assert out.read_bytes() == before


def test_the_writer_appends_whole_records_on_a_full_disk(tmp_path, monkeypatch):
    out = tmp_path / "results.jsonl"
    w = ResultsWriter(out)
    assert w.append(rec("collision_free"))
    size = out.stat().st_size
    full_disk_after(monkeypatch, free=10)
    with pytest.raises(OutputError, match="results.jsonl"):
        w.append(rec("shortest_soft"))
    assert out.stat().st_size == size and w.written == 1


def test_the_writer_never_records_a_key_twice(tmp_path):
    """A retried job can finish a method twice: the writer keeps the first record, in the file and in memory."""
    out = tmp_path / "results.jsonl"
    w = ResultsWriter(out)
    assert w.append(rec("casco_certain", realized_risk=1.0)) is True
    assert w.append(rec("casco_certain", realized_risk=9.0)) is False
    lines = out.read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["realized_risk"] == 1.0 and w.written == 1
    assert ResultsWriter(out).append(rec("casco_certain", realized_risk=9.0)) is False  # also after a restart


# ----------------------------------------------------------------------------- garbage at the end


def test_binary_bytes_at_the_end_are_reported_skipped_and_the_bench_resumes(tmp_path):
    out = tmp_path / "results.jsonl"
    write_lines(out, rec("collision_free"), rec("shortest_soft"), tail=b'{"family": "tab\xff\xfe\x00\x93')
    with pytest.warns(ResultsFileWarning) as w:
        jobs = pending_jobs(out, ["tabletop"], [0], ["collision_free", "shortest_soft", "uniform_mcr"], [CFG])
    msg = str(w[0].message)
    assert str(out) in msg and "line 3" in msg and "byte 0xff at offset" in msg
    assert [j.methods for j in jobs] == [["uniform_mcr"]]  # the bench resumes with what is missing
    assert len(out.read_text().splitlines()) == 2  # the garbage is gone, the records stay
    assert len(read_records(out)) == 2


def test_the_report_reads_past_garbage_with_a_warning(tmp_path):
    out = tmp_path / "results.jsonl"
    write_lines(out, rec("collision_free"), tail=b"\x00\x00\xc3(\n")
    with pytest.warns(ResultsFileWarning, match="the report leaves them out"):
        assert [r["method"] for r in read_records(out)] == ["collision_free"]


def test_rewriting_a_results_file_on_a_full_disk_leaves_it_and_no_temporary(tmp_path):
    """A real short write (the file-size limit stands in for the full disk)."""
    out = tmp_path / "results.jsonl"
    write_lines(out, *[rec(m, i, pad="x" * 200) for i in range(4) for m in ("collision_free", "shortest_soft")])
    with open(out, "ab") as f:
        f.write(b'{"cut')
    before = out.read_bytes()
    code = (
        "import resource, signal, sys, warnings\n"
        "warnings.simplefilter('ignore')\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({len(before) // 2}, {len(before) // 2}))\n"
        "from casco_robot.errors import OutputError\n"
        "from experiments.runner import load_done\n"
        "try:\n"
        "    load_done(__import__('pathlib').Path(sys.argv[1]))\n"
        "except OutputError as e:\n"
        "    print('OutputError:', e)\n"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, str(out)],
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.stderr == "" and p.stdout.startswith("OutputError:") and str(out) in p.stdout, (p.stdout, p.stderr)
    assert out.read_bytes() == before and sorted(q.name for q in tmp_path.iterdir()) == ["results.jsonl"]


# ----------------------------------------------------------------------------- one driver per results file


def test_a_second_bench_on_the_same_out_refuses_in_one_line(tmp_path, monkeypatch, capsys):
    res = tmp_path / "res"
    res.mkdir()
    ran = []
    monkeypatch.setattr(runner, "run_job", lambda *a: ran.append(a) or [])
    held = ResultsLock(res / "results.jsonl")  # what the first bench holds while it runs
    try:
        argv = ["bench", "--family", "tabletop", "--instances", "1", "--methods", "collision_free"]
        rc = main([*argv, "--workers", "1", "--out", str(res), "--quiet"])
    finally:
        held.release()
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and ran == [] and len(err) == 1, err
    assert err[0].startswith("casco-robot bench: error:") and f"pid {os.getpid()}" in err[0]
    assert "another bench run" in err[0]
    assert not (res / "results.jsonl.lock").exists()  # released: the next run may go


def test_a_lock_left_by_a_dead_run_does_not_block(tmp_path, monkeypatch):
    res = tmp_path / "res"
    res.mkdir()
    (res / "results.jsonl.lock").write_text("999999\n")  # a killed run's file: the kernel dropped its lock
    monkeypatch.setattr(runner, "run_job", lambda *a: [])
    out = runner.run(res / "results.jsonl", ["tabletop"], [0], ["collision_free"], [CFG], workers=1, progress=False)
    assert out["jobs"] == 1 and not (res / "results.jsonl.lock").exists()
