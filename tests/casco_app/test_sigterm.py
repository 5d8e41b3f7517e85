"""SIGTERM takes Ctrl-C's clean path (issue 31): casco_app/signals.py turns it into the command line's
interrupt, outputs being written are dropped, and the roadmap's edge-checking workers end quietly."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from casco_app import signals
from tests.experiments.benchproc import descendants

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))


@pytest.fixture
def default_sigterm():
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    signal.signal(signal.SIGTERM, previous)


def test_sigterm_becomes_the_interrupt_and_is_remembered(default_sigterm):
    seen = []

    def interrupt(signum, frame):  # what casco_app.cli._Interrupt.handler does
        seen.append(signum)
        raise KeyboardInterrupt

    previous = signals.install(interrupt)
    assert previous is signal.SIG_DFL and not signals.terminated()
    try:
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
        assert seen == [signal.SIGTERM] and signals.terminated()
        assert signals.exit_code(130) == 143 == signals.EXIT_TERMINATED
        assert signals.message("casco-robot").startswith("casco-robot: terminated (SIGTERM)")
    finally:
        signals.uninstall(previous)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_an_ignored_or_foreign_sigterm_handler_is_left_alone(default_sigterm):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # nohup, a supervisor
    assert signals.install() is None and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    signals.uninstall(None)
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN


BUILD = """
import sys, time
from casco_robot.scenarios import tabletop_instance
from planning.roadmap import RoadmapParams, build_roadmap
if sys.argv[1] == "handler":  # what the command line does once it installs casco_app.signals
    from casco_app import signals
    signals.install()
print("building", flush=True)
try:
    build_roadmap(tabletop_instance(0), RoadmapParams(n_nodes=1500, workers=2), progress=False)
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(130)
"""


@pytest.mark.parametrize("mode", ["default", "handler"])
def test_the_edge_checking_workers_end_quietly_when_the_driver_is_terminated(tmp_path, mode):
    p = subprocess.Popen(
        [sys.executable, "-c", BUILD, mode],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert p.stdout.readline().strip() == "building"
        t0 = time.monotonic()
        while len(descendants(p.pid)) < 2:  # the pool is up: its workers are checking edges
            assert p.poll() is None and time.monotonic() - t0 < 240, "no worker pool"
            time.sleep(0.05)
        time.sleep(0.5)
        workers = descendants(p.pid)
        p.send_signal(signal.SIGTERM)  # the driver alone, as `kill PID` or `timeout` send it
        out, err = p.communicate(timeout=60)  # returns once the workers have let go of stderr too
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert "Traceback" not in err and "BrokenPipeError" not in err and "KeyboardInterrupt" not in err, err

    def alive() -> list[int]:
        return [
            w for w in workers if Path(f"/proc/{w}").exists() and "zombie" not in Path(f"/proc/{w}/status").read_text()
        ]

    # a worker notices its driver gone within its 0.5 s poll; a loaded machine may schedule it later
    deadline = time.monotonic() + 15.0
    while alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    left = alive()
    assert left == [], (left, err)
    if mode == "handler":
        assert p.returncode == 130 and "interrupted" in out, (p.returncode, out, err)
    else:
        assert p.returncode == -signal.SIGTERM, (p.returncode, out, err)


CLI = [sys.executable, "-m", "casco_app.cli"]  # the command line as installed: its main installs the handler


def _terminate_after(cmd: list[str], cwd: Path, marker: str | None, delay: float) -> tuple[int, str, str]:
    p = subprocess.Popen(cmd, cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if marker:
        for line in p.stdout:
            if marker in line:
                break
    time.sleep(delay)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=240)
    return p.returncode, out, err


def test_a_terminated_recording_leaves_no_temporary_png(tmp_path):
    out = tmp_path / "rec"
    code, _, err = _terminate_after(
        [*CLI, "record", "--sim", "--frames", "400", "--objects", "2", "--out", str(out)],
        tmp_path,
        None,
        delay=25.0,
    )
    assert code == 143, err
    assert "Traceback" not in err
    left = [q.name for q in out.rglob("*") if q.name.startswith(".")]
    assert left == [], left  # no hidden .000123.*.tmp.png
    from perception.sources import RecordingSource

    assert len(RecordingSource(out)) >= 1  # readable up to its last whole frame


def test_a_terminated_demo_leaves_no_partial_recording(tmp_path):
    rrd = tmp_path / "out" / "demo.rrd"
    small = ["--seed", "1", "--objects", "3", "--nodes", "200", "--routes", "3", "--budget", "60", "--quiet"]
    args = ["demo", *small, "--cache-dir", str(tmp_path / "cache"), "--rerun", "save", str(rrd)]
    code, _, err = _terminate_after([*CLI, *args], tmp_path, "demo: tabletop", delay=1.0)
    assert code == 143, err
    assert list(rrd.parent.iterdir()) == []  # no .demo.*.tmp.rrd


def test_casco_robot_record_terminated_is_one_line_and_143(tmp_path):
    out = tmp_path / "rec"
    code, _, err = _terminate_after(
        [*CLI, "record", "--sim", "--frames", "400", "--objects", "2", "--out", str(out)], tmp_path, None, delay=25.0
    )
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 143 and len(lines) == 1, err
    assert lines[0] == signals.message("casco-robot"), err
    assert [q.name for q in out.rglob("*") if q.name.startswith(".")] == []
    assert (out / "casco-task.json").is_file()  # the frames it kept, and what they are for


def test_a_delegated_command_that_reports_its_own_interrupt_exits_143_when_terminated(monkeypatch, default_sigterm):
    """bench catches the interrupt itself (its line says the finished runs are recorded) and returns 130;
    the command line turns that into 143 when it was SIGTERM, and puts the default handler back."""
    from casco_app import cli

    def bench_like(name: str, argv: list[str]) -> int:
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            return -1  # no handler: a SIGTERM now would end the process without a word
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5.0)
        except KeyboardInterrupt:
            return 130
        return 0

    monkeypatch.setattr(cli, "_run_delegated", bench_like)
    assert cli.main(["bench", "--smoke"]) == 143
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_an_interrupted_recording_keeps_its_task_file(tmp_path, monkeypatch, capsys):
    """The recording stays readable up to its last whole frame, so it keeps what it is for: without the task
    file `run --recording` would reach whichever object its default target picks."""
    import json

    from casco_app import cli
    from perception.simcamera import SimulatedSource
    from perception.sources import RecordingSource

    class TwoThenInterrupt(SimulatedSource):
        reads = 0

        def read(self):
            TwoThenInterrupt.reads += 1
            if TwoThenInterrupt.reads > 2:
                raise KeyboardInterrupt
            return super().read()

    monkeypatch.setattr(cli, "SimulatedSource", TwoThenInterrupt)
    out = tmp_path / "rec"
    assert cli.main(["record", "--sim", "--frames", "10", "--objects", "2", "--out", str(out)]) == 130
    assert len(RecordingSource(out)) == 2
    task = json.loads((out / cli.TASK_FILE).read_text())
    assert task["expected_objects"] >= 2 and len(task["target_point"]) == 3
    assert [q.name for q in out.rglob("*") if q.name.startswith(".")] == []
    assert "interrupted" in capsys.readouterr().err
