"""Versioned JSON documents and atomic output files.

Every file the project writes as JSON (calibration extrinsics and views, the decomposition
cache, the benchmark instance table) carries a ``format`` name and an integer ``version``.
The reader names the file and the field that is wrong through the caller's error type, so
each subsystem keeps its own exception class.

Every output file (JSON documents, plans, recordings' manifests, Rerun recordings, reports,
exports, caches) goes through ``atomic_output``: it is written to a temporary file beside its
destination and renamed into place only when complete, so an interrupt or a crash leaves the
previous file (or nothing), never a truncated one. The file gets the permissions the user's
umask gives a new file (``tempfile`` alone would leave it 0600). ``check_writable`` probes a
destination before a long computation, so an unwritable output fails in seconds, not after
planning.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from casco_robot.errors import OutputError

ErrorFactory = Callable[[str, str, str], Exception]  # (file, field, problem) -> exception to raise


def read_json_document(
    path: str | os.PathLike, fmt: str, version: int, missing: str, error: ErrorFactory
) -> tuple[dict[str, Any], Callable[[str, str], Exception]]:
    """The JSON object in ``path`` with its ``format`` and ``version`` checked, and ``bad(field, problem)``
    that builds the caller's error naming this file (for the caller's own field checks)."""
    path = Path(path)

    def bad(field: str, problem: str) -> Exception:
        return error(str(path), field, problem)

    from casco_robot.textfile import NotText, decode_text

    try:
        doc = json.loads(decode_text(path.read_bytes()))
    except FileNotFoundError:
        raise bad("", missing) from None
    except NotText as exc:
        raise bad("", exc.problem) from None
    except json.JSONDecodeError as exc:
        raise bad("", f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise bad("", "top level must be an object")
    if doc.get("format") != fmt:
        raise bad("format", f"must be {fmt!r}, got {doc.get('format')!r}")
    v = doc.get("version")
    if isinstance(v, bool) or not isinstance(v, int):
        raise bad("version", f"must be an integer, got {v!r}")
    if v != version:
        raise bad("version", f"unsupported version {v}; this reader knows {version}")
    return doc, bad


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask (reading it means setting it, so briefly and under a lock)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _make_parent(path: Path) -> None:
    """Create ``path``'s folder, naming the ancestor that is a file or not writable if that fails."""
    parent = path.parent
    for anc in [parent, *parent.parents]:
        if anc.exists():
            if not anc.is_dir():
                raise OutputError(f"cannot write {path}: {anc} is a file, not a folder")
            break
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot write {path}: cannot create folder {parent}: {_why(e)}") from None


def check_writable(path: str | os.PathLike) -> Path:
    """Raise OutputError (one line) unless a file can be created at ``path``; creates missing parent folders.

    Probes by creating and removing a temporary file beside ``path``: permission bits alone
    say nothing for root or on a read-only mount."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    _make_parent(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=path.parent)
    except OSError as e:
        raise OutputError(f"cannot write {path}: folder {path.parent} is not writable ({_why(e)})") from None
    os.close(fd)
    os.unlink(tmp)
    return path


def check_writable_dir(path: str | os.PathLike) -> Path:
    """Raise OutputError unless ``path`` is (or can be created as) a folder files can be written into.
    Creates nothing: a missing folder is probed through its nearest existing ancestor; the writer creates it."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot write into {path}: it is a file, not a folder")
    probe = path  # a missing folder is not created here (a command that fails later leaves none behind):
    for anc in path.parents:  # its nearest existing ancestor must take it
        if anc.exists():
            if not anc.is_dir():
                raise OutputError(f"cannot create folder {path}: {anc} is a file, not a folder")
            probe = path if path.exists() else anc
            break
    try:
        fd, tmp = tempfile.mkstemp(prefix=".casco-", suffix=".probe", dir=probe)
    except OSError as e:
        raise OutputError(f"cannot write into folder {path}: {_why(e)}") from None
    os.close(fd)
    os.unlink(tmp)
    return path


def reserve_temp(path: str | os.PathLike) -> Path:
    """An empty temporary file beside ``path`` (same folder, so the final rename is atomic); it keeps
    ``path``'s suffix so writers that infer a format from the name still do. OutputError if impossible."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    _make_parent(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    except OSError as e:
        raise OutputError(f"cannot write {path}: folder {path.parent} is not writable ({_why(e)})") from None
    os.close(fd)
    return Path(tmp)


def commit_temp(tmp: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Give ``tmp`` the umask's permissions for a new file and rename it onto ``path``."""
    tmp, path = Path(tmp), Path(path)
    try:
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {_why(e)}") from None
    return path


@contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed onto ``path`` when the block ends normally,
    removed when it raises (KeyboardInterrupt included). OSErrors become a one-line OutputError."""
    path = Path(path)
    tmp = reserve_temp(path)
    try:
        try:
            yield tmp
        except OSError as e:
            raise OutputError(f"cannot write {path}: {_why(e)}") from None
        commit_temp(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, with umask permissions."""
    path = Path(path)
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    return path


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: every ``write`` checked (a short write is continued, an error
    such as a full disk raised), the file synced to the disk, then renamed into place; on any failure
    the temporary is removed and OutputError names ``path``."""
    path = Path(path)
    with atomic_output(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_TRUNC)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)
    return path


def write_json_atomic(path: str | os.PathLike, doc: Any, indent: int | None = 2) -> None:
    """Write JSON so that readers see either the old file or the complete new one, never a partial file."""
    write_text_atomic(path, json.dumps(doc, indent=indent) + "\n")
