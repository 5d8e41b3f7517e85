"""Checks a real Franka run makes before anything opens: the host's real-time setup.

libfranka (and franky on it) refuses to start a control loop in ``realtime = "enforce"`` mode unless
the kernel is a real-time one (``/sys/kernel/realtime`` reads 1, as libfranka's
``hasRealtimeKernel`` tests) and the process may take ``SCHED_FIFO`` priority (root, or an
``RLIMIT_RTPRIO`` above 0: Franka's installation guide gives a ``realtime`` group ``rtprio 99``).
Found only when the backend connects, after perception and planning, that costs the user the whole
run; :func:`realtime_problems` finds it first.
"""

from __future__ import annotations

import os
import platform
import resource
from pathlib import Path

from casco_robot.errors import ConfigError

REALTIME_FLAG = Path("/sys/kernel/realtime")


def realtime_problems(flag: Path = REALTIME_FLAG, rtprio: int | None = None, euid: int | None = None) -> list[str]:
    """What keeps libfranka's real-time mode from starting on this host (empty: nothing).
    ``rtprio`` / ``euid``: the soft RLIMIT_RTPRIO and effective user id (default: this process's)."""
    problems = []
    try:
        value = flag.read_text(encoding="ascii").strip()
    except OSError:
        value = None
    if value != "1":
        seen = "is missing" if value is None else f"reads {value!r}"
        problems.append(
            f"the kernel is not a real-time one ({flag} {seen}; running {platform.release()}): install a "
            "PREEMPT_RT kernel and boot it"
        )
    if rtprio is None:
        rtprio = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    if euid is None:
        euid = os.geteuid()
    if euid != 0 and rtprio != resource.RLIM_INFINITY and rtprio <= 0:
        problems.append(
            f"this user may not take real-time priority (ulimit -r is {rtprio}): add it to a group with "
            "'rtprio 99' in /etc/security/limits.conf and log in again"
        )
    return problems


def require_realtime(
    backend: str, realtime: str, flag: Path = REALTIME_FLAG, rtprio: int | None = None, euid: int | None = None
) -> None:
    """ConfigError naming every problem when ``realtime`` is "enforce" and the host cannot run it."""
    if realtime != "enforce":
        return
    problems = realtime_problems(flag, rtprio, euid)
    if problems:
        table = "franky" if backend == "franky" else "franka"
        raise ConfigError(
            f'--robot franka ({backend} backend, [{table}] realtime = "enforce") cannot run its 1 kHz loop on '
            f'this host: {"; ".join(problems)}. Nothing was opened. See docs/robot.md, "A first run on the real '
            f'robot", step 1; realtime = "ignore" is for simulators'
        )
