"""The benchmark's JSON-lines files (``results.jsonl``, ``sweep.jsonl``, ``runs.jsonl``): reading them
whatever a crash or a full disk left at their end, appending a record whole or not at all, and one
driver per file.

- :func:`read_jsonl` reads bytes, line by line: a line that is not UTF-8 or not a JSON object is
  reported (line number and byte offset) and skipped, never a ``UnicodeDecodeError``.
- :func:`append_record` writes one line with every write checked, syncs it, and on a failure
  (a full disk) truncates the file back to where it was: a record is there whole or not at all.
- :func:`holds_results_lock` makes a runner take ``<file>.lock`` (an ``flock`` with the holder's pid
  in it) for the run: a second bench on the same ``--out`` refuses in one line instead of doing every
  run twice. The kernel drops the lock when its process dies, so a killed run leaves no stale lock.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from casco_robot.errors import OutputError
from casco_robot.textfile import NotText, decode_text

F = TypeVar("F", bound=Callable[..., Any])


class ResultsFileWarning(UserWarning):
    """A results file held lines that are not whole records (cut short, not UTF-8, not JSON): they are skipped."""


def read_jsonl(path: str | os.PathLike[str]) -> tuple[list[tuple[bytes, dict[str, Any]]], list[str]]:
    """The JSON objects of ``path`` with their raw lines, and what was wrong with every other non-blank
    line (``"line 7 (byte offset 1234): ..."``). A missing file has neither."""
    p = Path(path)
    if not p.exists():
        return [], []
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise OutputError(f"cannot read {p}: {e.strerror or e}") from None
    good: list[tuple[bytes, dict[str, Any]]] = []
    bad: list[str] = []
    offset = 0
    for n, line in enumerate(raw.split(b"\n"), 1):
        start, offset = offset, offset + len(line) + 1
        if not line.strip():
            continue
        try:
            doc = json.loads(decode_text(line, start))
        except NotText as e:
            bad.append(f"line {n}: {e.problem}")
            continue
        except json.JSONDecodeError as e:
            bad.append(f"line {n} (byte offset {start}): not a whole JSON record ({e.msg})")
            continue
        if not isinstance(doc, dict):
            bad.append(f"line {n} (byte offset {start}): not a JSON object")
            continue
        good.append((line, doc))
    return good, bad


def skipped_lines_message(path: str | os.PathLike[str], problems: list[str], consequence: str) -> str:
    """One line saying how many lines of ``path`` were skipped, the first reason, and what follows."""
    more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
    return f"{path}: skipped {len(problems)} line(s) that are not whole records ({problems[0]}{more}); {consequence}"


def append_record(path: str | os.PathLike[str], record: dict[str, Any]) -> None:
    """Append ``record`` as one JSON line, whole or not at all: every write checked, the file synced, and on a
    failure truncated back to its size before; OutputError naming ``path``."""
    data = (json.dumps(record, sort_keys=True) + "\n").encode()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    except OSError as e:
        raise OutputError(f"cannot append a record to {path}: {e.strerror or e}") from None
    try:
        size = os.fstat(fd).st_size
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        except BaseException as e:  # a full disk, or an interrupt between two writes
            # an interrupt after the last write (during fsync, slow on a busy disk) leaves the line whole:
            # it stays; a part-written line, or a disk that refused the data or the sync, is taken back
            if view or isinstance(e, OSError):
                try:
                    os.ftruncate(fd, size)
                except OSError:
                    pass
            if isinstance(e, OSError):
                raise OutputError(
                    f"cannot append a record to {path}: {e.strerror or e}; the file is left as it was"
                ) from None
            raise
    finally:
        os.close(fd)


class ResultsLock:
    """``<path>.lock`` held with ``flock`` while this process writes ``path``; OutputError (one line, naming
    the other process) when another process holds it."""

    def __init__(self, path: str | os.PathLike[str]):
        import fcntl

        self.path = Path(path)
        self.lock = self.path.with_name(self.path.name + ".lock")
        self.fd: int | None = None
        while self.fd is None:
            try:
                fd = os.open(self.lock, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as e:
                raise OutputError(f"cannot lock {self.path}: cannot create {self.lock}: {e.strerror or e}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 64).decode("ascii", "replace").strip() or "?"
                os.close(fd)
                raise OutputError(
                    f"{self.path} is being written by another bench run (pid {holder}, lock file {self.lock}); "
                    "wait for it to finish or use another --out"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the holder removed the file between our open and our lock: take the new one
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self.fd = fd

    def release(self) -> None:
        """Remove the lock file and let go of the lock (removed first, so no one locks a file about to vanish)."""
        if self.fd is not None:
            self.lock.unlink(missing_ok=True)
            os.close(self.fd)
            self.fd = None


def holds_results_lock(run: F) -> F:
    """Decorate a runner whose first argument is its results file: it holds that file's ResultsLock throughout."""

    @functools.wraps(run)
    def locked(out_path: str | os.PathLike[str], *args: Any, **kwargs: Any) -> Any:
        Path(out_path).parent.mkdir(parents=True, exist_ok=True)
        lock = ResultsLock(out_path)
        try:
            return run(out_path, *args, **kwargs)
        finally:
            lock.release()

    return locked  # type: ignore[return-value]
