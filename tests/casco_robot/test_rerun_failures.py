"""Rerun failures never crash a run (issue 31): a saved recording whose writer fails is one error at once,
with its temporary removed; a missing or unreachable viewer is one warning and the run goes on without
logging; an address that is not one is an error before any work."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from casco_app import cli
from casco_app.cli import main
from casco_robot.errors import ConfigError
from casco_robot.rerun_log import RerunLog, RerunTarget, RerunWarning

ROOT = Path(__file__).resolve().parents[2]
# 8 routes: with 3, every route of seed 1 pushes its target (target_displaced) and the demo has no plan
SMALL = ["--seed", "1", "--objects", "3", "--nodes", "200", "--routes", "8", "--budget", "60", "--quiet"]
LIMITED = (
    "import resource, signal, sys\n"
    "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
    "resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
)


def _run(code: str, *args: str, cwd: Path, timeout: float = 300.0, env: dict | None = None):
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=cwd,
        env=dict(env or os.environ, PYTHONPATH=str(ROOT)),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_a_recording_whose_writer_fails_is_an_error_within_seconds_and_leaves_no_temporary(tmp_path):
    """The file-size limit stands in for a full disk: the writer thread fails on a real short write."""
    code = LIMITED.format(limit=200_000) + (
        "import json, time, numpy as np\n"
        "from casco_robot.errors import OutputError\n"
        "from casco_robot.rerun_log import RerunLog, RerunTarget\n"
        "log = RerunLog(RerunTarget('save', sys.argv[1]))\n"
        "t0 = time.monotonic(); out = {'error': None}\n"
        "try:\n"
        "    for k in range(400):\n"
        "        log.at_frame(k)\n"
        "        log.rec.log('/img', log.rr.Image(np.random.default_rng(k).integers(0, 255, (120, 160, 3), np.uint8)))\n"
        "        time.sleep(0.05)\n"
        "    log.close()\n"
        "except OutputError as e:\n"
        "    out['error'] = str(e)\n"
        "out['seconds'] = time.monotonic() - t0\n"
        "print(json.dumps(out))\n"
    )
    rrd = tmp_path / "demo.rrd"
    p = _run(code, str(rrd), cwd=tmp_path)
    assert p.returncode == 0 and p.stderr.strip() == "", p.stderr  # no traceback, no Rust log lines
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["error"] is not None and str(rrd) in out["error"], out
    assert out["seconds"] < 5.0, out  # at once, not when the run ends
    assert list(tmp_path.iterdir()) == []  # the temporary is gone, no truncated recording


def test_a_recording_without_room_for_its_layout_goes_without_it(tmp_path):
    """rerun-sdk's flush and disconnect wait forever when its file writer dies with the blueprint in flight
    (with 8-16 kB left, about half the runs hung past a minute instead of failing in 1.5 s): a saved
    recording is sent its layout only with LAYOUT_ROOM to spare, and is written whole without it."""
    from rerun.chunk import RrdReader

    from casco_robot.rerun_log import LAYOUT_ROOM

    code = LIMITED.format(limit=500_000) + (
        "from casco_robot.rerun_log import RerunLog, RerunTarget\n"
        "with RerunLog(RerunTarget('save', sys.argv[1])) as log:\n"
        "    log.log_search(1, 2, 1, 0.0, 1.0)\n"
    )
    rrd = tmp_path / "small.rrd"
    p = _run(code, str(rrd), cwd=tmp_path)
    assert p.returncode == 0 and p.stderr.strip() == "", p.stderr
    reader = RrdReader(str(rrd))
    assert reader.blueprints() == [] and len(reader.recordings()) == 1  # the data whole, the layout left out
    assert LAYOUT_ROOM > 500_000
    with RerunLog(RerunTarget("save", str(tmp_path / "roomy.rrd"))) as log:
        log.log_search(1, 2, 1, 0.0, 1.0)
    assert len(RrdReader(str(tmp_path / "roomy.rrd")).blueprints()) == 1


def test_demo_with_a_failing_recording_is_one_line_exit_2_and_no_temporary(tmp_path):
    code = LIMITED.format(limit=1_000_000) + "from casco_app.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    out = tmp_path / "out"
    args = ["demo", *SMALL, "--cache-dir", str(tmp_path / "cache"), "--rerun", "save", str(out / "demo.rrd")]
    p = _run(code, *args, cwd=tmp_path)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("casco-robot: error: cannot write") and "demo.rrd" in lines[0]
    assert list(out.iterdir()) == []


def test_spawn_without_a_viewer_warns_once_and_the_demo_runs_without_logging(tmp_path):
    env = dict(os.environ, PATH=str(tmp_path))  # no `rerun` executable anywhere
    code = "import sys\nfrom casco_app.cli import main\nsys.exit(main(sys.argv[1:]))\n"
    p = _run(code, "demo", *SMALL, "--cache-dir", str(tmp_path / "cache"), "--rerun", "spawn", cwd=tmp_path, env=env)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 0 and len(lines) == 1, p.stderr
    assert lines[0].startswith("casco-robot: warning: --rerun spawn") and "without Rerun logging" in lines[0]
    assert "execution: reached_goal" in p.stdout


def test_spawn_without_a_viewer_is_a_warning_not_an_exception(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.warns(RerunWarning, match="no Rerun viewer could be started"):
        log = RerunLog(RerunTarget("spawn"))
    assert not log.enabled
    log.at_frame(0)
    log.log_search(1, 1, 1, 0.0, 1.0)
    log.close()


def test_an_unreachable_viewer_is_a_warning_at_once(tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.warns(RerunWarning, match=f"no Rerun viewer at rerun\\+http://127.0.0.1:{port}/proxy"):
        log = RerunLog(RerunTarget.parse(f"connect 127.0.0.1:{port}"))
    assert not log.enabled
    log.close()


@pytest.mark.parametrize("address", ["garbage", "http://127.0.0.1:9876", "rerun+http://:9876/proxy", "a:b:c"])
def test_an_address_that_is_not_a_viewer_url_is_refused_naming_it(address):
    with pytest.raises(ConfigError, match="not a Rerun viewer address"):
        RerunTarget.parse(f"connect {address}")


def test_connect_garbage_is_one_line_before_any_work(monkeypatch, capsys):
    monkeypatch.setattr(cli, "demo_world", lambda *a: pytest.fail("the address is checked first"))
    assert main(["demo", "--rerun", "connect", "garbage"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rerun connect 'garbage'" in err[0] and "HOST:PORT" in err[0]


def test_viewer_addresses_are_normalised():
    assert RerunTarget.parse("connect 127.0.0.1:9876").path == "rerun+http://127.0.0.1:9876/proxy"
    assert RerunTarget.parse("connect rerun+http://10.0.0.2:9876/proxy").path == "rerun+http://10.0.0.2:9876/proxy"
