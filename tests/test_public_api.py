"""The public names of every package: importable from the package, documented, and cheap to import."""

import importlib
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGES = ("casco_app", "casco_robot", "planning", "perception", "risk", "execution", "calibration", "experiments")
HEAVY = ("mujoco", "pinocchio", "open3d", "cv2", "rerun", "coacd", "ruckig", "trimesh", "pylibfranka")
ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("package", PACKAGES)
def test_every_exported_name_resolves_to_a_documented_object(package):
    pkg = importlib.import_module(package)
    assert pkg.__all__, f"{package} exports nothing"
    undocumented = []
    for name in pkg.__all__:
        obj = getattr(pkg, name)  # raises AttributeError naming the name if the table is wrong
        doc = (obj.__doc__ or "").strip()
        # a dataclass without a docstring gets its signature as __doc__: that documents nothing
        if (inspect.isclass(obj) or inspect.isfunction(obj)) and (not doc or doc.startswith(f"{obj.__name__}(")):
            undocumented.append(name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            # a package's own name, or one of the shared model it hands on (planning's bits / mask_of)
            assert obj.__module__.split(".")[0] in (package, "casco_robot"), (
                f"{package}.{name} comes from {obj.__module__}"
            )
    assert not undocumented, f"{package} exports names without a docstring: {undocumented}"
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        pkg.not_a_name  # noqa: B018


def test_importing_a_package_loads_no_heavy_dependency():
    code = (
        f"import sys\nfor p in {PACKAGES!r}: __import__(p)\nprint(','.join(h for h in {HEAVY!r} if h in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "", f"importing the packages loaded {out}"


def test_from_package_import_gives_the_defining_modules_object():
    from planning import Planner, PlannerOptions
    from planning.planner import Planner as P2
    from planning.planner import PlannerOptions as O2

    assert Planner is P2 and PlannerOptions is O2
