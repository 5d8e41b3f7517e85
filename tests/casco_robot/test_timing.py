import numpy as np
import pytest

from casco_robot.errors import TrajectoryError
from casco_robot.robot import Q_HOME, Q_MAX, Q_MIN
from casco_robot.timing import Limits, check_limits, time_edge


@pytest.mark.parametrize("speed", [1.0, 0.5, 0.2])
def test_edges_sampled_at_1khz_respect_scaled_limits_and_end_at_target(speed):
    rng = np.random.default_rng(int(speed * 10))
    lim = Limits.panda(speed)
    for _ in range(20):
        a, b = rng.uniform(Q_MIN, Q_MAX), rng.uniform(Q_MIN, Q_MAX)
        tr = time_edge(a, b, speed)
        t, q, qd, qdd, qddd = tr.sample_rate(1000.0)
        assert check_limits(q, qd, qdd, qddd, lim) == []
        # finite differences of the samples agree with the analytic derivatives' limits too
        assert np.all(np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None] <= lim.velocity * (1 + 1e-6))
        assert np.array_equal(q[-1], b) or np.allclose(q[-1], b, atol=1e-12, rtol=0)
        assert np.allclose(qd[-1], 0, atol=1e-9) and np.allclose(qdd[-1], 0, atol=1e-9)
        assert np.allclose(qd[0], 0) and np.allclose(qdd[0], 0)
        # the executed path is the straight segment the roadmap checked
        s = (q - a) @ (b - a) / np.dot(b - a, b - a)
        assert np.allclose(q, a + np.outer(s, b - a), atol=1e-9)


def test_one_joint_is_at_its_limit_so_the_law_is_time_optimal_for_the_segment():
    tr = time_edge(Q_HOME, Q_HOME + 0.8, 1.0)
    t, q, qd, qdd, qddd = tr.sample_rate(10000.0)
    lim = Limits.panda(1.0)
    ratios = [np.max(np.abs(x) / L) for x, L in ((qd, lim.velocity), (qdd, lim.acceleration), (qddd, lim.jerk))]
    assert max(ratios) > 0.99


def test_bad_inputs():
    with pytest.raises(TrajectoryError, match="speed factor"):
        Limits.panda(0.0)
    q = Q_HOME.copy()
    q[3] = 0.5  # joint 4 upper limit is -0.0698
    with pytest.raises(TrajectoryError, match="joints \\[4\\]"):
        time_edge(Q_HOME, q)
    assert time_edge(Q_HOME, Q_HOME).duration == 0.0
