"""Versioned JSON documents: one reader that checks ``format`` and ``version`` and one atomic writer.

Every file the project writes as JSON (calibration extrinsics and views, the decomposition
cache, the benchmark instance table) carries a ``format`` name and an integer ``version``.
The reader names the file and the field that is wrong through the caller's error type, so
each subsystem keeps its own exception class.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

ErrorFactory = Callable[[str, str, str], Exception]  # (file, field, problem) -> exception to raise


def read_json_document(path: str | os.PathLike, fmt: str, version: int, missing: str, error: ErrorFactory):
    """The JSON object in ``path`` with its ``format`` and ``version`` checked, and ``bad(field, problem)``
    that builds the caller's error naming this file (for the caller's own field checks)."""
    path = Path(path)

    def bad(field: str, problem: str) -> Exception:
        return error(str(path), field, problem)

    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise bad("", missing) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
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


def write_json_atomic(path: str | os.PathLike, doc: Any, indent: int | None = 2) -> None:
    """Write JSON so that readers see either the old file or the complete new one, never a partial file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=indent)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
