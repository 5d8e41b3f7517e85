"""An ``os`` module stand-in for tests that make a system call fail: every name of ``os``, some replaced."""

from __future__ import annotations

import errno
import os
import types
from collections.abc import Callable
from typing import Any


def os_with(**replaced: Any) -> types.SimpleNamespace:
    """A namespace with every public name of ``os``, ``replaced`` ones swapped (monkeypatch a module's ``os``)."""
    proxy = types.SimpleNamespace(**{k: getattr(os, k) for k in dir(os) if not k.startswith("__")})
    for name, value in replaced.items():
        setattr(proxy, name, value)
    return proxy


def full_disk_write(left: list[int]) -> Callable[[int, Any], int]:
    """An ``os.write`` for a device that takes ``left[0]`` more bytes (a budget the caller may share with other
    stand-ins): it writes what fits, then fails with ENOSPC."""

    def write(fd: int, data: Any) -> int:
        if left[0] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = min(len(data), left[0])
        left[0] -= n
        return os.write(fd, bytes(data[:n]))

    return write
