"""Where a benchmark ran: the machine and the versions of the packages its numbers depend on.

Results move with the physics engine and with the CPU: the same demo plans risk 1.0 on MuJoCo
4.0.1 and 4.0 on 4.2.0, and executes to realized risk 1.0 on one CPU and 4.0 on another with the
same package versions (floating-point rounding of SIMD code paths). Every benchmark record and
report therefore names both (docs/measurements.md, "Reproducibility").
"""

from __future__ import annotations

import functools
import os
import platform
from importlib import metadata

# the packages whose versions change the numbers (physics, kinematics, timing, perception)
PACKAGES = ("mujoco", "numpy", "scipy", "pin", "ruckig", "open3d", "opencv-python-headless", "trimesh", "coacd")


def machine() -> str:
    """CPU count and model, Python and OS, in one line."""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), platform.processor())
    except OSError:
        cpu = platform.processor()
    return f"{os.cpu_count()} CPU cores ({cpu}), no GPU, Python {platform.python_version()}, {platform.system()}"


@functools.cache
def software() -> str:
    """``name version`` of each package in :data:`PACKAGES` (``name absent`` when not installed)."""
    out = []
    for name in PACKAGES:
        try:
            out.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            out.append(f"{name} absent")
    return ", ".join(out)


@functools.cache
def environment() -> str:
    """The machine and the software, as every record carries it."""
    return f"{machine()}; {software()}"
