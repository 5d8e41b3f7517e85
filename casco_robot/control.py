"""The arm's position targets along a timed edge: the one control law of the simulated Panda.

Both the planner's rollouts and the simulated execution backend steer the MuJoCo arm with
these targets, so what was predicted is what the simulated robot does. Physics step k starts
from the state at t_k; its target is the reference q(t_k) plus a feed-forward offset
(kv qd + tau) / kp, tau the arm's inverse dynamics along the straight joint-space path: the
position actuators' PD then acts about the reference and the free arm tracks it closely, where
plain targets lag (figures: docs/measurements.md, "The shared model").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from casco_robot.timing import EdgeTrajectory

if TYPE_CHECKING:
    import mujoco


class ArmController:
    """Position targets for the arm of a MuJoCo world (gains read from its actuators)."""

    def __init__(self, model: mujoco.MjModel, feedforward: bool = True) -> None:
        import mujoco

        from casco_robot.robot import mujoco_robot_spec

        self._mujoco = mujoco
        self.dt = float(model.opt.timestep)
        self.kp = model.actuator_gainprm[:7, 0].copy()
        self.kv = -model.actuator_biasprm[:7, 2].copy()
        self.feedforward = feedforward
        spec = mujoco_robot_spec()  # the bare arm: inverse dynamics without objects in contact
        spec.option.timestep = self.dt
        self._id_model = spec.compile()
        self._id_data = mujoco.MjData(self._id_model)

    def targets(self, traj: EdgeTrajectory) -> tuple[np.ndarray, np.ndarray]:
        """(ctrl, q_ref): per physics step the actuator targets and the reference configuration the
        state should reach at the end of the step. Empty arrays for a zero-length edge."""
        n_steps = int(np.ceil(traj.duration / self.dt - 1e-9))
        if not n_steps:
            return np.zeros((0, 7)), np.zeros((0, 7))
        k = np.arange(n_steps)
        q_ref = traj.sample(np.minimum((k + 1) * self.dt, traj.duration))[0]
        s, sd, sdd, _ = traj.path_parameter(k * self.dt)
        ctrl = traj.q_start + np.outer(s, traj.delta) + self._feedforward(traj.q_start, traj.delta, s, sd, sdd)
        return np.ascontiguousarray(ctrl), np.ascontiguousarray(q_ref)

    def _feedforward(
        self, q_u: np.ndarray, delta: np.ndarray, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray
    ) -> np.ndarray:
        """On a straight path tau = M(q) delta sdd + c(q, delta) sd^2 + b delta sd (gravity is
        compensated), so M(q) delta and c(q, delta) are evaluated at 17 points and interpolated."""
        n = len(s)
        if not self.feedforward:
            return np.zeros((n, 7))
        mujoco = self._mujoco
        mi, di = self._id_model, self._id_data
        damping = mi.dof_damping[:7]
        nodes = np.linspace(0.0, 1.0, 17)
        inertia, coriolis = np.empty((len(nodes), 7)), np.empty((len(nodes), 7))
        for j, sj in enumerate(nodes):
            di.qpos[:7] = q_u + sj * delta
            di.qvel[:7], di.qacc[:7] = 0.0, delta
            mujoco.mj_inverse(mi, di)
            inertia[j] = di.qfrc_inverse[:7]
            di.qvel[:7], di.qacc[:7] = delta, 0.0
            mujoco.mj_inverse(mi, di)
            coriolis[j] = di.qfrc_inverse[:7] - damping * delta
        sc = np.clip(s, 0.0, 1.0)
        A = np.stack([np.interp(sc, nodes, inertia[:, i]) for i in range(7)], axis=1)
        C = np.stack([np.interp(sc, nodes, coriolis[:, i]) for i in range(7)], axis=1)
        qd = np.outer(sd, delta)
        tau = A * sdd[:, None] + C * (sd * sd)[:, None] + damping * qd
        return (qd * self.kv + tau) / self.kp
