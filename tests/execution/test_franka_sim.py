"""FrankaBackend against a running franka-sim server over loopback (opt-in).

franka-sim lives in its own virtual environment (it pins old numpy and mujoco) and needs an
FR3/Panda MJCF given by $FR3_MJCF when offline. Start it, then run with
``CASCO_FRANKA_SIM=127.0.0.1`` and pylibfranka importable; otherwise this module is skipped.
"""

import os

import numpy as np
import pytest

pytest.importorskip("pylibfranka")
from casco_robot.robot_settings import RobotSettings
from casco_robot.scene import Arrangement  # noqa: E402
from execution.backend import TrajectoryCheck  # noqa: E402
from execution.executor import ExecutorOptions  # noqa: E402

ADDRESS = os.environ.get("CASCO_FRANKA_SIM")
pytestmark = pytest.mark.skipif(
    not ADDRESS, reason="set CASCO_FRANKA_SIM to the address of a running franka-sim server"
)


def test_follow_a_timed_edge_on_franka_sim_and_come_back():
    from casco_robot.timing import time_edge
    from execution.backend import BackendError
    from execution.franka_backend import FrankaBackend, FrankaOptions

    fb = FrankaBackend(ADDRESS, FrankaOptions(realtime="ignore", final_tolerance=0.05))
    q0 = fb.read_joints()
    target = q0 + np.array([0.15, -0.1, 0.1, 0.1, 0.0, 0.1, 0.2])
    try:
        fb.follow(time_edge(q0, target, 0.3))
    except BackendError as e:
        pytest.fail(f"franka-sim refused or aborted the motion: {e}")
    reached = fb.read_joints()
    back = time_edge(reached, q0, 0.3)
    fb.follow(back)
    print(
        "franka-sim tracking: max |q - target| after the edge",
        np.abs(reached - target).max(),
        "rad; commands sent",
        fb.commands_sent,
    )
    assert np.abs(reached - target).max() < 0.05
    assert np.abs(fb.read_joints() - q0).max() < 0.05


def test_executor_runs_a_plan_open_loop_on_franka_sim():
    from execution.executor import Executor, Plan
    from execution.franka_backend import FrankaBackend, FrankaOptions

    # franka-sim tracks the Panda model loosely (about 15 mrad at the end of an edge), so the
    # start check is widened here; the blended start of the command stream absorbs the offset.
    loose = TrajectoryCheck(start_tolerance=0.05)
    fb = FrankaBackend(ADDRESS, FrankaOptions(realtime="ignore", final_tolerance=0.05, check=loose))
    q0 = fb.read_joints()
    configs = np.array([q0, q0 + np.array([0.1, 0.1, -0.1, 0.1, 0.1, -0.1, 0.1]), q0])
    empty = Arrangement(np.zeros((0, 3)), np.zeros((0, 4)))
    plan = Plan([0, 1, 2], configs, [empty, empty], [0, 0], [0, 0])
    report = Executor(
        fb, [], options=ExecutorOptions(robot=RobotSettings(speed_factor=0.3), start_tolerance=0.05, check=loose)
    ).run(plan, lambda v, x, z: None, start_arrangement=empty)
    assert report.status == "reached_goal" and len(report.edges) == 2 and report.replans == []
    assert np.abs(fb.read_joints() - q0).max() < 0.05
