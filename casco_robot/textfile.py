"""Reading the text files a user hands the project (configurations, label tables, task files,
intrinsics, results lines): one decoder that names the file and the byte offset of what is wrong.

Text is UTF-8 (a byte-order mark is dropped) or UTF-16 with its mark (what a Windows shell's
``>`` writes). Anything else (Latin-1, binary bytes) is refused with the offending byte and its
offset, never a ``UnicodeDecodeError`` traceback.
"""

from __future__ import annotations

import codecs
import os
from collections.abc import Callable
from pathlib import Path

from casco_robot.errors import ConfigError

__all__ = ["NotText", "decode_text", "read_text"]


class NotText(ValueError):
    """Bytes that are not UTF-8 (or marked UTF-16) text. ``problem`` says which byte, where, and what to do;
    ``offset`` is the byte's offset in the decoded bytes."""

    def __init__(self, problem: str, offset: int):
        self.problem = problem
        self.offset = offset
        super().__init__(problem)


def decode_text(raw: bytes, base_offset: int = 0) -> str:
    """``raw`` as text (UTF-8, UTF-8 with a BOM, or UTF-16 with its BOM); NotText naming the first bad byte.

    ``base_offset`` is added to the offset in the message (for a line of a larger file)."""
    if raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16")
        except UnicodeDecodeError as e:
            at = base_offset + e.start
            raise NotText(f"not valid UTF-16 text at byte {at}; save it as UTF-8", at) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        at = base_offset + e.start
        raise NotText(f"not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {at}); save it as UTF-8", at) from None


def read_text(path: str | os.PathLike[str], what: str = "file", error: Callable[[str], Exception] = ConfigError) -> str:
    """The text of ``path`` (see :func:`decode_text`). ``error(message)`` is raised, the message naming
    the file, when it is missing, a folder, unreadable or not text (default: ConfigError)."""
    p = Path(path)
    if p.is_dir():
        raise error(f"{what} {p} is a folder, not a file")
    if not p.is_file():
        raise error(f"{what} {p} does not exist")
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise error(f"{what} {p} cannot be read: {e.strerror or e}") from None
    try:
        return decode_text(raw)
    except NotText as e:
        raise error(f"{p}: {e.problem}") from None
