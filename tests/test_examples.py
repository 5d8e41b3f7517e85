"""Every script in examples/ runs at smoke size and prints what it promises (so the examples cannot rot).

The scripts run as a user runs them (``python examples/NAME.py --smoke``) in one scratch
directory, so the roadmaps of the examples that share a scene are built once.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

# What each example must print: lines that only a correct run produces.
EXPECTED = {
    "plan_scene_file.py": ["status optimal", "edge 0:", "direct [", "cascade ["],
    "build_scene.py": ["status optimal", "cascade"],
    "replay_plan.py": [
        "casco_certain: optimal",
        "replay: success True",
        "the replay realizes the predicted displaced set: True",
        "shortest_soft:",
    ],
    "execute_with_perturbation.py": ["plan: optimal", "replan after edge", "execution: reached_goal, 1 replans"],
    "log_run_to_rerun.py": [
        "execution: reached_goal",
        "/camera/color",
        "/search/upper_bound",
        "/execution/observed",
        "figure written to",
    ],
}
EXTRA_ARGS = {"log_run_to_rerun.py": ["--figure", "run.png"]}


def test_every_example_has_an_expectation():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECTED)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("examples")


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_runs_at_smoke_size(name, workdir):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [sys.executable, str(EXAMPLES / name), "--smoke", *EXTRA_ARGS.get(name, [])]
    proc = subprocess.run(cmd, cwd=workdir, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{name} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr[-3000:]}"
    missing = [s for s in EXPECTED[name] if s not in proc.stdout]
    assert not missing, f"{name} did not print {missing}:\n{proc.stdout}"
    if name == "log_run_to_rerun.py":
        assert (workdir / "run.rrd").stat().st_size > 0 and (workdir / "run.png").read_bytes()[:4] == b"\x89PNG"
