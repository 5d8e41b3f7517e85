"""SIGTERM takes the path Ctrl-C takes: the command stops where it is, every output still being written
is dropped (temporary files removed, the previous file left), and the process says so in one line and
exits with 143 (128 + SIGTERM, what a shell reports for a terminated job).

Without a handler SIGTERM ends Python at once: no ``finally`` runs, so partial Rerun recordings
(``.demo.*.tmp.rrd``) and temporary PNGs stay behind and nothing is said. :func:`install` turns the
signal into the interrupt the command line already handles for SIGINT (``casco_app.cli._Interrupt``):
the handler records that it was SIGTERM, then calls the SIGINT handler it is given, which marks the
interrupt seen and raises KeyboardInterrupt (or defers it while native modules load). The command
line then asks :func:`terminated` to choose the message and the exit code.

``casco_app.cli.main`` installs it next to its SIGINT handler and puts the previous one back when
it returns; the Ctrl-C branch of its ``except`` prints :func:`message` and returns
:data:`EXIT_TERMINATED` when :func:`terminated`. A delegated command (``bench``) that reports the
interrupt itself and returns 130 is mapped by :func:`exit_code`.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

EXIT_TERMINATED = 128 + int(signal.SIGTERM)  # 143

Handler = Callable[[int, FrameType | None], Any]


class _Term:
    seen = False


def _raise_interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def install(interrupt: Handler | None = None) -> Any:
    """Handle SIGTERM as ``interrupt`` (the command line's SIGINT handler; default: raise KeyboardInterrupt),
    remembering that it was SIGTERM. Returns the previous handler for :func:`uninstall`, or None when
    nothing was installed: outside the main thread, or when SIGTERM is ignored (``nohup``, a supervisor)
    or already has someone else's handler."""
    _Term.seen = False
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        return None
    forward = interrupt or _raise_interrupt

    def on_sigterm(signum: int, frame: FrameType | None) -> None:
        _Term.seen = True
        forward(signum, frame)

    return signal.signal(signal.SIGTERM, on_sigterm)


def uninstall(previous: Any) -> None:
    """Put back the SIGTERM handler :func:`install` replaced (nothing if it replaced none)."""
    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, previous)


def terminated() -> bool:
    """Whether SIGTERM arrived since :func:`install`."""
    return _Term.seen


def message(prog: str) -> str:
    """The one line a terminated command prints."""
    return f"{prog}: terminated (SIGTERM); outputs not written (previous files are left as they were)"


def exit_code(code: int) -> int:
    """``code``, or EXIT_TERMINATED when SIGTERM arrived (for a command that reported the interrupt itself)."""
    return EXIT_TERMINATED if _Term.seen else code
