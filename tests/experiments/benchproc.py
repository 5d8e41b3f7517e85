"""Helpers for tests that run ``casco-robot bench`` as a separate process and interrupt it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def start_bench(args: list[str]) -> subprocess.Popen:
    """``casco-robot bench ARGS`` of this checkout in its own session (so a signal can reach its whole group)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, "-m", "casco_app.cli", "bench", *args],
        cwd=ROOT,
        env=env,
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # a background job would ignore Ctrl-C
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def lines(path: Path) -> list[str]:
    return [ln for ln in path.read_text().splitlines() if ln.strip()] if path.exists() else []


def keys(path: Path) -> list[tuple]:
    return [(r["family"], r["instance"], r["method"], r["config"]) for r in map(json.loads, lines(path))]


def wait_for_records(path: Path, n: int, proc: subprocess.Popen, timeout: float = 300.0) -> None:
    t0 = time.monotonic()
    while len(lines(path)) < n:
        assert proc.poll() is None, f"bench ended (rc {proc.returncode}) before {n} records: {proc.stderr.read()}"
        assert time.monotonic() - t0 < timeout, f"no {n} records in {timeout} s"
        time.sleep(0.2)


def descendants(pid: int) -> set[int]:
    """Every living process below ``pid`` (through /proc)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            children.setdefault(ppid, []).append(int(d))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def alive(pids: set[int]) -> set[int]:
    """The processes of ``pids`` that still exist and are not zombies."""
    out = set()
    for p in pids:
        try:
            state = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            out.add(p)
    return out


def group(pgid: int) -> set[int]:
    """Living processes of process group ``pgid`` (what a terminal's job would still hold)."""
    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                out.add(int(d))
    return out
