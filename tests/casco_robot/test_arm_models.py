"""The robot section's arm model: FR3 joint ranges and its position-based velocity limit reach the
time law, the 1 kHz check and the roadmap; the Panda's figures are untouched."""

from __future__ import annotations

import numpy as np
import pytest

from casco_robot.errors import TrajectoryError
from casco_robot.robot import Q_HOME, Q_MAX, Q_MIN, V_MAX, robot_for
from casco_robot.robot_settings import FR3, PANDA
from casco_robot.timing import EdgeTrajectory, Limits, position_velocity_excess, time_edge
from execution.backend import validate_trajectory


def test_the_panda_tables_are_the_one_source_of_its_limits() -> None:
    assert np.array_equal(Q_MIN, PANDA.q_min) and np.array_equal(Q_MAX, PANDA.q_max)
    assert np.array_equal(V_MAX, PANDA.v_max)
    q1 = Q_HOME + 0.3
    a, b = time_edge(Q_HOME, q1, 0.5), EdgeTrajectory(Q_HOME, q1, Limits.panda(0.5))
    assert a.duration == b.duration and a.limits.arm is PANDA  # the Panda's law is the one it was


def test_fr3_velocity_law_matches_libfranka_at_a_range_end() -> None:
    """libfranka's rate limiter, joint 1: min(2.62, max(0, -0.30 + sqrt(12 (2.7501 - q))))."""
    q = np.array(Q_HOME)
    for q1 in (0.0, 2.0, 2.7, 2.74):
        q[0] = q1
        _, hi = FR3.velocity_bounds(q)
        assert hi[0] == pytest.approx(min(2.62, max(0.0, -0.30 + np.sqrt(12.0 * (2.7501 - q1)))))
    q[0] = 2.74
    lo, _ = FR3.velocity_bounds(q)
    assert -lo[0] == pytest.approx(2.62)  # moving away from the end: the full speed


def test_an_fr3_edge_into_a_range_end_is_timed_slower_and_passes_the_1khz_check() -> None:
    q0, q1 = np.array(Q_HOME), np.array(Q_HOME)
    q0[0], q1[0] = 1.2, 2.70  # joint 1 runs at full speed towards the FR3's end at 2.7437
    plain = EdgeTrajectory(q0, q1, Limits.of(FR3, 1.0))  # constant limits only: too fast near the end
    assert position_velocity_excess(plain, FR3) > 1.05
    with pytest.raises(TrajectoryError, match="position-based velocity"):
        validate_trajectory(plain, q0)
    timed = time_edge(q0, q1, 1.0, FR3)
    assert position_velocity_excess(timed, FR3) <= 1.0 and timed.duration > plain.duration
    validate_trajectory(timed, q0)  # the FR3's full limits at 1 kHz
    panda = time_edge(q0, q1, 1.0)  # the Panda has no position-based limit: its law is unchanged
    assert panda.duration == EdgeTrajectory(q0, q1, Limits.panda(1.0)).duration


def test_fr3_ranges_refuse_what_the_panda_allows() -> None:
    q = np.array(Q_HOME)
    q[5] = 0.3  # the Panda's joint 6 reaches down to -0.0175 rad, the FR3's only to 0.5445
    time_edge(Q_HOME, q, 0.5)
    with pytest.raises(TrajectoryError, match=r"outside the FR3's joint limits at joints \[6\]"):
        time_edge(Q_HOME, q, 0.5, FR3)


def test_the_fr3_robot_samples_within_its_ranges_and_keys_its_roadmaps_apart() -> None:
    from casco_robot.scenarios import tabletop
    from planning.roadmap import RoadmapParams, build_roadmap, roadmap_key

    scene = tabletop(0, 6)
    params = RoadmapParams(n_nodes=80, k_neighbors=8, n_routes=2, seed=1)
    fr3 = robot_for(FR3)
    assert robot_for(PANDA) is not fr3 and fr3.arm is FR3
    rm = build_roadmap(scene, params, progress=False, robot=fr3)
    lo, hi = np.array(FR3.q_min), np.array(FR3.q_max)
    assert np.all(rm.configs >= lo - 1e-9) and np.all(rm.configs <= hi + 1e-9)
    assert roadmap_key(scene, params, FR3) != roadmap_key(scene, params)
    assert roadmap_key(scene, params, PANDA) == roadmap_key(scene, params)  # old caches stay valid
