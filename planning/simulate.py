"""Simulate(X, e) with physics: the phases of one rollout of one edge (docs/design.md, "Rollout of an edge").

A rollout works on a :class:`RolloutContext`, nothing else: the compiled MuJoCo model and data it
steps, the sweep whose kinematics data its exact checks use, the chunk buffers, the counters it
writes, and the :class:`RolloutSetup` every rollout of one transition model reads (options, X0 and
what is derived from it once, step sizes, state indices). The transition model
(planning/rollout.py) owns one context for the calling thread and one per rollout thread
(planning/speculation.py), so threads share nothing they write.

:class:`Rollout` runs the phases: start (full reset, robot at rest at q_u, objects at rest at X,
the free prefix skipped), chunks of ``check_interval`` physics steps each checked for every failure
(contacts, displacement, tracking, objects, settled), then the verdict (unsettled at the cap, the
certain-label check of a forgiven deflection, snap, the sets A_e and B_e). The decisions are those
of the module docstring of planning/rollout.py.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from casco_robot.geometry import normalize_quaternion
from casco_robot.objectsets import mask_where, names_of
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory
from planning.batch import RolloutCancelled, Task
from planning.rollout_options import RolloutError, RolloutOptions, RolloutStats
from planning.sweep import RobotSweep
from planning.transition import Edge, Transition


@dataclass(slots=True, eq=False)
class EdgeData:
    """What the transition model prepares for one directed edge: the sweep samples (``configs``) and
    the robot geoms' poses along them, the commanded end configuration, the certain label once known,
    and, built on the first rollout only (``MujocoTransitionModel._trajectory``), the timed trajectory,
    the per-step actuator targets ``ctrl``, reference configurations ``q_cmd`` and path parameters
    ``s_end`` at the end of each step. Rollout threads only read it (a certain label two threads
    compute is the same value)."""

    key: Edge
    q_end: np.ndarray
    configs: np.ndarray
    geom_pos: np.ndarray
    geom_mat: np.ndarray
    certain: int | None = None
    ctrl: np.ndarray | None = None
    q_cmd: np.ndarray | None = None
    traj: EdgeTrajectory | None = None
    s_end: np.ndarray | None = None


def lowest_points(obj_pts: np.ndarray, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """Per object, the height of its lowest point at (positions, quats); ``obj_pts`` (n, k, 3) its points."""
    if len(obj_pts) == 0:
        return np.zeros(0)
    w, x, y, z = (quats[:, i : i + 1] for i in range(4))
    row = np.concatenate([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)  # third row of R
    return positions[:, 2] + np.einsum("okj,oj->ok", obj_pts, row).min(axis=1)


@dataclass(eq=False)
class RolloutSetup:
    """What every rollout of one transition model reads, computed once: the options, X0 (the episode
    start every displacement is measured from) and what depends on it, the objects' names, flags and
    points, the workspace, the step sizes of the two phases, the state indices of MuJoCo's rollout
    function, the deviation weights R, the shortcut margin and the certain labels. Shared by the
    model's contexts; ``warned_free`` is its only field a rollout writes (warn once per model)."""

    options: RolloutOptions
    mujoco: ModuleType
    x0: Arrangement
    names: tuple[str, ...]  # object names in scene order (for failure details)
    never_disturb: np.ndarray  # (n,) bool
    target: int  # the goal's target object (-1: the goal is no object): displacing it fails ("target_displaced")
    obj_pts: np.ndarray  # (n, k, 3) object points in the object frame, padded (support check)
    start_low: np.ndarray  # (n,) lowest point of each object at X0
    ws_lower: np.ndarray
    ws_upper: np.ndarray
    deviation_weights: np.ndarray  # R: |q - q_d| @ R bounds the deviation of any robot point
    shortcut_margin: float
    certain: Callable[[EdgeData, RobotSweep], int]  # the edge's certain label, computed with a sweep's data
    dt: float  # physics timestep
    noslip: int  # the model's noslip iterations
    settle_dt: float  # step of the settle phase
    settle_phase: bool  # the settle phase changes the step or the noslip iterations
    switch_steps: int  # steps after the edge's end at which the settle phase starts
    cap_steps: int  # steps after the edge's end up to the settle cap
    chunked: bool  # a chunk's steps in one call to MuJoCo's rollout (not with island sleeping)
    ctrl_spec: int  # the state components a chunk's rollout call sets per step (mjSTATE_CTRL)
    qpos_at: int  # where qpos and qvel start in a full physics state
    qvel_at: int
    cos_rot_tol: float = field(init=False)
    cos_snap_rot: float = field(init=False)
    warned_free: bool = False

    def __post_init__(self) -> None:
        self.cos_rot_tol = np.cos(self.options.rotation_tolerance / 2.0)
        self.cos_snap_rot = np.cos(self.options.snap_rotation / 2.0)

    @property
    def n_obj(self) -> int:
        """Number of movable objects."""
        return len(self.names)

    def beyond_tolerance(self, pos: np.ndarray, quat: np.ndarray, p_ref: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """True where an object's pose (any leading shape, last axis the objects' coordinates) is out of the
        displacement tolerance (position or rotation) of its reference pose."""
        o = self.options
        return (((pos - p_ref) ** 2).sum(-1) > o.position_tolerance**2) | (
            np.abs((quat * q_ref).sum(-1)) < self.cos_rot_tol
        )

    def free_prefix_steps(self, x: Arrangement, ed: EdgeData, sweep: RobotSweep) -> int:
        """Physics steps at the start of the edge that cannot touch an object at ``x``: the commanded
        sweep keeps the shortcut margin up to the sample before its first approach, and the free arm
        stays within ``free_deviation`` of its command, so until then the rollout is the reference
        motion with the objects at rest (0 when the edge starts near an object)."""
        if (
            not self.options.skip_free_prefix
            or self.n_obj == 0
            or ed.ctrl is None
            or len(ed.ctrl) == 0
            or ed.s_end is None
        ):
            return 0
        k = sweep.first_approach(ed.configs, ed.geom_pos, x, self.shortcut_margin)
        if k == 0:
            return 0
        s_safe = (k - 1) / (len(ed.configs) - 1)
        return int(np.searchsorted(ed.s_end, s_safe, side="right"))


@dataclass(eq=False)
class RolloutContext:
    """Where a rollout runs: the shared setup, a compiled MuJoCo model and its data, the sweep whose
    kinematics data the exact checks use, the chunk buffers, the counters the rollout writes and the
    thread task being run (its ``cancelled`` flag is checked per chunk). Each rollout thread owns one
    with a copy of the compiled model (the settle phase changes its timestep) and its own data."""

    setup: RolloutSetup
    model: Any  # mujoco.MjModel
    data: Any  # mujoco.MjData
    sweep: RobotSweep
    stats: RolloutStats
    qbuf: np.ndarray  # (check_interval, nq) qpos after each step of a chunk
    vbuf: np.ndarray  # (check_interval, nv) qvel
    sbuf: np.ndarray  # (check_interval, nsensordata) sensor values
    cmd_rows: np.ndarray  # (check_interval, 7) commanded configurations of a chunk's steps
    stepper: Any  # mujoco._rollout.Rollout
    state0: np.ndarray  # (1, full physics state size): a chunk's start state
    warm0: np.ndarray  # (1, nv): its warm start
    states: np.ndarray  # (1, check_interval, full physics state size): the chunk's states
    controls: np.ndarray  # (1, check_interval, nu): the chunk's controls
    task: Task | None = None

    @classmethod
    def create(
        cls, setup: RolloutSetup, model: Any, data: Any, sweep: RobotSweep, stats: RolloutStats
    ) -> RolloutContext:
        """A context with buffers for ``setup.options.check_interval`` steps of ``model``."""
        from mujoco import _rollout

        mujoco = setup.mujoco
        c = setup.options.check_interval
        ns = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return cls(
            setup=setup,
            model=model,
            data=data,
            sweep=sweep,
            stats=stats,
            qbuf=np.zeros((c, model.nq)),
            vbuf=np.zeros((c, model.nv)),
            sbuf=np.zeros((c, max(model.nsensordata, 1))),
            cmd_rows=np.empty((c, 7)),
            # A chunk's steps in one call to MuJoCo's rollout (in this thread, GIL released for the whole
            # chunk): from the data's full physics state and warm start, the chunk's controls, its states and
            # sensor values out; it leaves the data at the chunk's end, as stepping one by one does, bit for bit.
            stepper=_rollout.Rollout(nthread=0),
            state0=np.zeros((1, ns)),
            warm0=np.zeros((1, model.nv)),
            states=np.zeros((1, c, ns)),
            controls=np.zeros((1, c, model.nu)),
        )


class Rollout:
    """One physics rollout of one edge from one arrangement in a context: its phases (start with the
    free prefix, chunks of physics steps each checked for every failure, settle, verdict) and what they
    accumulate (object flags in scene order, lengths in m, times in s)."""

    __slots__ = (
        "ctx",
        "setup",
        "x",
        "ed",
        "ctrl",
        "q_cmd",
        "traj",
        "out_tol",
        "moved",
        "moved_far",
        "pre_out",
        "touched",
        "first_touch",
        "contact_seen",
        "free_dev",
        "penetration",
        "peak_force",
        "start_overlap",
        "ref_actual",
        "ref_commanded",
        "ref_distance",
        "over_time",
        "transient",
        "failure",
        "detail",
        "calm_time",
        "still",
        "settled",
        "n_traj",
        "switch",
        "total",
        "dt",
        "step",
        "first",
        "ps",
        "qs",
        "pos_last",
        "quat_last",
    )

    def __init__(self, ctx: RolloutContext, x: Arrangement, ed: EdgeData) -> None:
        if ed.ctrl is None or ed.q_cmd is None or ed.traj is None:
            raise RolloutError(f"edge {ed.key} has no trajectory yet (MujocoTransitionModel._trajectory)")
        n_obj = ctx.setup.n_obj
        self.ctx, self.setup, self.x, self.ed = ctx, ctx.setup, x, ed  # where it runs, X, the edge
        self.ctrl, self.q_cmd, self.traj = ed.ctrl, ed.q_cmd, ed.traj  # the edge's timed trajectory
        self.out_tol = np.zeros(n_obj, dtype=bool)  # out of tolerance of X0 at some step
        self.moved = np.zeros(n_obj, dtype=bool)  # beyond the snap threshold from the edge's start at some step
        self.moved_far = np.zeros(n_obj, dtype=bool)  # beyond the displacement tolerance from the edge's start
        self.pre_out = np.zeros(n_obj, dtype=bool)  # already out of tolerance of X0 when the edge starts
        self.touched = np.zeros(n_obj, dtype=bool)  # a robot contact at some step
        self.first_touch = -1  # first step of the current chunk with a robot contact (-1: none)
        self.contact_seen = False
        self.free_dev = 0.0  # largest deviation bound before the first contact
        self.penetration = 0.0
        self.peak_force = 0.0
        self.start_overlap = False  # the edge starts in contact
        # last exactly evaluated deviation: actual and commanded configuration (None: none yet), distance
        self.ref_actual: np.ndarray | None = None
        self.ref_commanded: np.ndarray | None = None
        self.ref_distance = 0.0
        self.over_time = 0.0  # s the deviation has stayed beyond blocked_deviation
        self.transient = False  # the deviation went beyond blocked_deviation at some step
        self.failure: str | None = None
        self.detail = ""
        self.calm_time = 0.0
        self.still: tuple[np.ndarray, np.ndarray, float] | None = None  # poses the objects stayed within snap of, since
        self.settled = n_obj == 0
        self.pos_last, self.quat_last = x.positions, x.quaternions  # object poses at the last chunk's end

    def run(self) -> Transition:
        """Simulate(X, e) with physics: start, then chunks of physics steps each checked for every
        failure (contacts, displacement, tracking, objects, settled), then the verdict."""
        x, ed = self.x, self.ed
        self._start(x, ed)
        task = self.ctx.task
        while self.step < self.total:
            if task is not None and task.cancelled:
                raise RolloutCancelled
            c, s0 = self._advance(ed)
            if self._check_contacts(c, s0):
                break
            self._track_displacement(c)
            if self._check_tracking(ed, c, s0) or self._check_objects(c) or self._check_settled(c, s0):
                break
        return self._verdict(x, ed)

    def _start(self, x: Arrangement, ed: EdgeData) -> None:
        """Full reset, robot at rest at q_u, objects at rest at X; with a free prefix the physics
        starts at its end, the arm on its reference state (position and velocity)."""
        setup, ctx = self.setup, self.ctx
        m, d = ctx.model, ctx.data
        n_obj = setup.n_obj
        m.opt.timestep = setup.dt  # a previous rollout may have left the settle phase's settings
        m.opt.noslip_iterations = setup.noslip
        setup.mujoco.mj_resetData(m, d)
        q_u = ed.configs[0]
        d.qpos[:7] = q_u
        d.ctrl[:7] = q_u
        if n_obj:
            ob = d.qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)
            ob[:, :3] = x.positions
            ob[:, 3:] = x.quaternions
        self.n_traj = len(self.ctrl)
        self.switch = self.n_traj + setup.switch_steps if setup.settle_phase else -1
        self.total = self.n_traj + setup.cap_steps
        self.dt = setup.dt
        self.step = self.first = setup.free_prefix_steps(x, ed, ctx.sweep)
        if self.first:
            q0_ref, qd0_ref = (a[0] for a in self.traj.sample(np.array([self.first * setup.dt]))[:2])
            d.qpos[:7] = q0_ref
            d.qvel[:7] = qd0_ref
        self.ps, self.qs = x.positions, x.quaternions
        if n_obj:
            x0 = setup.x0
            self.pre_out = setup.beyond_tolerance(x.positions, x.quaternions, x0.positions, x0.quaternions)

    def _time_at(self, k: int) -> float:
        """Simulated time at the end of step k (0-based count of steps done)."""
        setup = self.setup
        if self.switch < 0 or k <= self.switch:
            return k * setup.dt
        return self.switch * setup.dt + (k - self.switch) * setup.settle_dt

    def _advance(self, ed: EdgeData) -> tuple[int, int]:
        """Up to ``check_interval`` physics steps into the chunk buffers (the edge's targets, then
        hold q_v); at the settle switch the step may become coarser. Returns (steps, first step)."""
        setup, ctx = self.setup, self.ctx
        m, d, opt = ctx.model, ctx.data, setup.options
        step = self.step
        if step == self.switch:  # the arm has stopped: the settle phase may take a coarser step
            m.opt.timestep = self.dt = setup.settle_dt
            m.opt.noslip_iterations = opt.settle_noslip_iterations
        c = min(opt.check_interval, self.total - step, self.switch - step if step < self.switch else opt.check_interval)
        s0 = step
        qbuf, vbuf, sbuf = ctx.qbuf, ctx.vbuf, ctx.sbuf
        ctrl_seq, q_end, n_traj = self.ctrl, ed.q_end, self.n_traj
        if setup.chunked:
            mujoco = setup.mujoco
            k = min(max(n_traj - step, 0), c)  # steps of the chunk still on the edge's targets; then hold q_v
            u = ctx.controls[0, :c]
            u[:k] = ctrl_seq[step : step + k]
            u[k:] = q_end
            mujoco.mj_getState(m, d, ctx.state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            ctx.warm0[0] = d.qacc_warmstart
            states = ctx.states[:, :c]
            sens = sbuf[None, :c] if m.nsensordata else None
            ctx.stepper.rollout(
                [m], [d], c, setup.ctrl_spec, ctx.state0, ctx.warm0, ctx.controls[:, :c], states, sens, None
            )
            qbuf[:c] = states[0, :, setup.qpos_at : setup.qpos_at + m.nq]
            vbuf[:c] = states[0, :, setup.qvel_at : setup.qvel_at + m.nv]
            self.step = step + c
            return c, s0
        qpos, qvel, ctrl, sens_now = d.qpos, d.qvel, d.ctrl, d.sensordata
        step_fn = setup.mujoco.mj_step
        for j in range(c):
            if step < n_traj:
                ctrl[:] = ctrl_seq[step]
            elif step == n_traj:
                ctrl[:] = q_end
            step_fn(m, d)
            qbuf[j] = qpos
            vbuf[j] = qvel
            sbuf[j] = sens_now
            step += 1
        self.step = step
        return c, s0

    def _check_contacts(self, c: int, s0: int) -> bool:
        """Robot-object contacts of the chunk: which objects were touched, the deepest penetration,
        the peak contact force (blocked above ``force_limit``). True when the rollout failed."""
        setup, ctx = self.setup, self.ctx
        opt, n_obj = setup.options, setup.n_obj
        self.first_touch = -1
        if n_obj:
            sb = ctx.sbuf[:c].reshape(c, n_obj, 5)
            found = sb[:, :, 0] > 0.5  # (c, n_obj) robot touches object
            if found.any():
                self.touched |= found.any(axis=0)
                self.first_touch = int(np.argmax(found.any(axis=1)))
                reported = np.where(found, -sb[:, :, 1], 0.0)
                if reported.max() > self.penetration:
                    # reported depths above half the slack are re-measured geometrically
                    for j, i in np.argwhere(reported > max(self.penetration, 0.5 * opt.contact_slack)):
                        self.penetration = max(self.penetration, ctx.sweep.penetration(ctx.qbuf[j], int(i)))
                    small = reported <= 0.5 * opt.contact_slack
                    self.penetration = max(self.penetration, float(reported[small].max(initial=0.0)))
                hand = opt.force_measure == "hand"
                # per step and object (c, n_obj); "hand": per step the net force of every object (c, 1)
                f2 = (sb[:, :, 2:5].sum(axis=1, keepdims=True) ** 2).sum(-1) if hand else (sb[:, :, 2:5] ** 2).sum(-1)
                chunk_peak = float(np.sqrt(f2.max()))
                if chunk_peak > self.peak_force:
                    self.peak_force = chunk_peak
                    if opt.robot.force_limit is not None and self.peak_force > opt.robot.force_limit:
                        k, i = np.unravel_index(int(np.argmax(f2)), f2.shape)
                        on = "on the hand" if hand else f"on {setup.names[int(i)]!r}"
                        self.failure, self.detail = (
                            "blocked",
                            f"robot-object contact force {self.peak_force:.0f} N {on} > limit {opt.robot.force_limit:.0f} N at t={self._time_at(s0 + int(k) + 1):.3f} s",
                        )
                        return True
        if s0 == self.first:
            self.start_overlap = self.first_touch == 0
        return False

    def _track_displacement(self, c: int) -> None:
        """Displaced at some step of the chunk = out of tolerance of the episode-start pose X0, and
        moved beyond the snap threshold from the edge-start pose."""
        setup = self.setup
        n_obj = setup.n_obj
        if not n_obj:
            return
        opt = setup.options
        p0, q0 = setup.x0.positions, setup.x0.quaternions
        obj = self.ctx.qbuf[:c, 7 : 7 + 7 * n_obj].reshape(c, n_obj, 7)
        pos, quat = obj[:, :, :3], obj[:, :, 3:]
        self.out_tol |= setup.beyond_tolerance(pos, quat, p0, q0).any(axis=0)
        dps = ((pos - self.ps) ** 2).sum(-1)
        dqs = np.abs((quat * self.qs).sum(-1))
        self.moved |= ((dps > opt.snap_position**2) | (dqs < setup.cos_snap_rot)).any(axis=0)
        if self.pre_out.any():
            self.moved_far |= ((dps > opt.position_tolerance**2) | (dqs < setup.cos_rot_tol)).any(axis=0)
        self.pos_last, self.quat_last = pos[-1], quat[-1]

    def _check_tracking(self, ed: EdgeData, c: int, s0: int) -> bool:
        """Deviation of the arm from its commanded path: the free arm's deviation before the first
        contact (the shortcut margin's assumption) and *blocked* (sustained or peak deviation).
        True when the rollout failed."""
        setup, ctx = self.setup, self.ctx
        opt = setup.options
        qbuf, cmd_rows = ctx.qbuf, ctx.cmd_rows
        a, b = s0, min(s0 + c, self.n_traj)
        if b > a:
            cmd_rows[: b - a] = self.q_cmd[a:b]
        cmd_rows[max(b - a, 0) : c] = ed.q_end
        dev = np.abs(qbuf[:c, :7] - cmd_rows[:c]) @ setup.deviation_weights
        if not self.contact_seen:
            upto = c if self.first_touch < 0 else self.first_touch
            if upto:
                self.free_dev = max(self.free_dev, float(dev[:upto].max()))
            self.contact_seen = self.first_touch >= 0
        if self.over_time > 0.0 or dev.max() > opt.blocked_deviation:
            over = self._deviation_over(dev, qbuf[:c, :7], cmd_rows[:c])
            if over.any():
                self.transient = True
            for k in range(c):
                if over[k] == 2:
                    self.failure, self.detail = (
                        "blocked",
                        f"robot deviation > {opt.blocked_peak * 100:.1f} cm at t={self._time_at(s0 + k + 1):.3f} s",
                    )
                    return True
                self.over_time = self.over_time + self.dt if over[k] else 0.0
                if self.over_time >= opt.blocked_duration - 1e-9:
                    self.failure, self.detail = (
                        "blocked",
                        f"robot deviation > {opt.blocked_deviation * 100:.1f} cm for {opt.blocked_duration:.2f} s at t={self._time_at(s0 + k + 1):.3f} s",
                    )
                    return True
        return False

    def _deviation_over(self, dev: np.ndarray, qa: np.ndarray, qc: np.ndarray) -> np.ndarray:
        """Per step of a chunk: 0 = every robot point within blocked_deviation of its commanded place,
        1 = some point beyond it, 2 = beyond blocked_peak. ``dev`` is the cheap upper bound R|q - q_d|
        (see docs/measurements.md#the-blocked-screen); exact link-hull deviations are computed only where
        neither it nor the triangle inequality around the last exact value (``ref_actual``,
        ``ref_commanded``, ``ref_distance``) decides: |D(a, c) - D(a_ref, c_ref)| <= R|a - a_ref| + R|c - c_ref|."""
        setup = self.setup
        opt, R = setup.options, setup.deviation_weights
        thr, peak = opt.blocked_deviation, opt.blocked_peak
        out = np.zeros(len(dev), dtype=np.int8)
        for k in np.nonzero(dev > thr)[0]:
            if self.ref_actual is not None and self.ref_commanded is not None:
                slack = float(np.abs(qa[k] - self.ref_actual) @ R) + float(np.abs(qc[k] - self.ref_commanded) @ R)
                lo, hi = self.ref_distance - slack, self.ref_distance + slack
                if hi <= thr:
                    continue
                if lo > thr and min(hi, dev[k]) <= peak:
                    out[k] = 1
                    continue
            exact = self.ctx.sweep.max_point_deviation(qa[k], qc[k])
            self.ref_actual, self.ref_commanded, self.ref_distance = qa[k].copy(), qc[k].copy(), exact
            out[k] = 2 if exact > peak else int(exact > thr)
        return out

    def _check_objects(self, c: int) -> bool:
        """Object failures at the chunk's end: fell off its support, left the workspace, a
        never_disturb object or the goal's target displaced. True when the rollout failed."""
        setup = self.setup
        n_obj = setup.n_obj
        if not n_obj:
            return False
        names, pos = setup.names, self.pos_last
        low = lowest_points(setup.obj_pts, pos, self.quat_last)
        fell = low < setup.start_low - setup.options.fall_drop
        if fell.any():
            i = int(np.argmax(fell))
            self.failure, self.detail = (
                "fell_off_support",
                f"object {names[i]!r} dropped {(setup.start_low[i] - low[i]) * 100:.1f} cm below its support",
            )
            return True
        obj = self.ctx.qbuf[:c, 7 : 7 + 7 * n_obj].reshape(c, n_obj, 7)
        outside = ((obj[:, :, :3] < setup.ws_lower) | (obj[:, :, :3] > setup.ws_upper)).any(axis=(0, 2))
        if outside.any():
            i = int(np.argmax(outside))
            self.failure, self.detail = "left_workspace", f"object {names[i]!r} left the workspace"
            return True
        bad = self._displaced() & setup.never_disturb
        if bad.any():
            i = int(np.argmax(bad))
            self.failure, self.detail = "never_disturb", f"never-disturb object {names[i]!r} displaced"
            return True
        t = setup.target
        if t >= 0 and self._displaced()[t]:
            dp = float(np.linalg.norm(pos[t] - setup.x0.positions[t]))
            self.failure, self.detail = "target_displaced", f"the target {names[t]!r} displaced ({dp * 1e3:.0f} mm)"
            return True
        return False

    def _displaced(self) -> np.ndarray:
        """Displaced during this edge: out of tolerance of X0 and moved beyond the snap threshold; an
        object already out of tolerance when the edge starts only when it moves out of tolerance of its
        edge-start pose (it is paid already, pay-once: its sub-tolerance jostling by neighbours and
        contact jitter changes no cost, and would make the sets flip under a 1 mm nudge of the scene)."""
        return self.out_tol & self.moved & (~self.pre_out | self.moved_far)

    def _check_settled(self, c: int, s0: int) -> bool:
        """Settle phase (the arm holds q_v): every object below the settle speeds for
        ``settle_window``. True when the rollout is over (settled)."""
        setup = self.setup
        opt, n_obj, n_traj = setup.options, setup.n_obj, self.n_traj
        if n_obj:
            if self.step > n_traj and self.over_time == 0.0:
                vel = self.ctx.vbuf[:c, 7 : 7 + 6 * n_obj].reshape(c, n_obj, 6)
                lin2, ang2 = opt.robot.settle_linear_speed**2, opt.robot.settle_angular_speed**2
                calm = (((vel[:, :, :3] ** 2).sum(-1) < lin2) & ((vel[:, :, 3:] ** 2).sum(-1) < ang2)).all(axis=1)
                calm[: max(n_traj - s0, 0)] = False  # only the hold phase counts
                if calm.all():
                    self.calm_time += c * self.dt
                else:
                    self.calm_time = (c - 1 - int(np.nonzero(~calm)[0][-1])) * self.dt
                if self.calm_time >= opt.robot.settle_window - 1e-9:
                    self.settled = True
                    return True
                if self._still_for(opt) >= opt.robot.settle_still_window - 1e-9:
                    self.settled = True
                    return True
            elif self.step > n_traj:
                self.still = None
            return False
        return (
            self.step >= n_traj and self._time_at(self.step) - self._time_at(n_traj) >= opt.robot.settle_window - 1e-9
        )

    def _still_for(self, opt: RolloutOptions) -> float:
        """Seconds every object has stayed within the snap thresholds of where it was when that began
        (checked at chunk ends; restarts when one leaves them)."""
        now = self._time_at(self.step)
        pos, quat = self.pos_last, self.quat_last
        if self.still is not None:
            p, q, t0 = self.still
            if (((pos - p) ** 2).sum(-1) <= opt.snap_position**2).all() and (
                np.abs((quat * q).sum(-1)) >= self.setup.cos_snap_rot
            ).all():
                return now - t0
        self.still = (pos.copy(), quat.copy(), now)
        return 0.0

    def _verdict(self, x: Arrangement, ed: EdgeData) -> Transition:
        """The transition: unsettled at the cap, the certain-label check of a forgiven deflection,
        then snap and the sets A_e (touched) and B_e (the other displaced ones); stats counted."""
        setup, ctx = self.setup, self.ctx
        opt = setup.options
        failure, detail = (
            self._unsettled() if self.failure is None and not self.settled else (self.failure, self.detail)
        )
        pos_end, quat_end = self._end_poses()
        ctx.model.opt.timestep = setup.dt
        ctx.model.opt.noslip_iterations = setup.noslip
        self._count()
        displaced = self._displaced()
        if failure is None and (self.transient or self.penetration > opt.contact_slack) and setup.n_obj:
            failure, detail = self._deflected_past(ed, displaced)
        if failure is None and not self.start_overlap:  # an overlap the edge starts in is not the contact model's doing
            ctx.stats.max_penetration = max(ctx.stats.max_penetration, self.penetration)
        if failure is not None:
            ctx.stats.failures[failure] = ctx.stats.failures.get(failure, 0) + 1
            return Transition(None, 0, 0, failure, True, detail, self.peak_force)
        # snap: objects that ended (almost) where the edge started keep their exact pose
        ps, qs = self.ps, self.qs
        dps = ((pos_end - ps) ** 2).sum(-1)
        dqs = np.abs((quat_end * qs).sum(-1))
        keep = (dps <= opt.snap_position**2) & (dqs >= setup.cos_snap_rot)
        if keep.all():
            x_new = x
        else:
            pos_end[keep] = ps[keep]
            quat_end[keep] = qs[keep]
            x_new = Arrangement(pos_end, quat_end)
        return Transition(
            x_new,
            mask_where(displaced & self.touched),
            mask_where(displaced & ~self.touched),
            None,
            True,
            "",
            self.peak_force,
        )

    def _unsettled(self) -> tuple[str, str]:
        """The failure of a rollout that reached the settle cap, naming what still moves and how fast."""
        setup = self.setup
        opt, n_obj = setup.options, setup.n_obj
        lin2, ang2 = opt.robot.settle_linear_speed**2, opt.robot.settle_angular_speed**2
        vel = self.ctx.data.qvel[7 : 7 + 6 * n_obj].reshape(n_obj, 6)
        lin, ang = np.linalg.norm(vel[:, :3], axis=1), np.linalg.norm(vel[:, 3:], axis=1)
        moving = [
            f"{setup.names[i]} ({lin[i] * 1e3:.1f} mm/s, {ang[i]:.2f} rad/s)"
            for i in np.nonzero((lin**2 >= lin2) | (ang**2 >= ang2))[0]
        ]
        return (
            "unsettled",
            f"still moving {opt.robot.settle_cap:.1f} s after the edge: {', '.join(moving) or 'calm for less than the settle window'}",
        )

    def _end_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """The objects' final positions and unit quaternions (copies of the data's)."""
        n_obj = self.setup.n_obj
        qpos = self.ctx.data.qpos
        pos_end = qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)[:, :3].copy()
        quat_end = (
            normalize_quaternion(qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)[:, 3:].copy()) if n_obj else np.zeros((0, 4))
        )
        return pos_end, quat_end

    def _count(self) -> None:
        """The rollout's counters into the context's stats; warn once per model when the free arm
        deviated beyond ``free_deviation`` (the shortcut's margin assumes it does not)."""
        setup, st = self.setup, self.ctx.stats
        opt = setup.options
        step, n_traj, first = self.step, self.n_traj, self.first
        st.rollouts += 1
        st.physics_steps += step - first
        st.skipped_steps += first
        st.settle_steps += max(step - max(n_traj, first), 0)
        st.settle_time += max(self._time_at(step) - self._time_at(max(n_traj, first)), 0.0)
        st.max_free_deviation = max(st.max_free_deviation, self.free_dev)
        st.max_peak_force = max(st.max_peak_force, self.peak_force)
        if self.free_dev > opt.free_deviation and not setup.warned_free:
            setup.warned_free = True
            warnings.warn(
                f"free-arm deviation {self.free_dev * 1e3:.2f} mm exceeds RolloutOptions.free_deviation "
                f"{opt.free_deviation * 1e3:.2f} mm: the contact-free shortcut's margin is too small for this robot/speed",
                RuntimeWarning,
                stacklevel=5,
            )

    def _deflected_past(self, ed: EdgeData, displaced: np.ndarray) -> tuple[str | None, str]:
        """A forgiven transient deflected the arm beyond the bound the certain labels assume (or a hard
        impact pressed deeper than their contact slack): an object the commanded sweep passes through that
        is still within tolerance and was not displaced means the arm was pushed around it, i.e. stopped on
        its path: "blocked" (keeps certain_direct sound). (None, "") when there is no such object."""
        setup = self.setup
        x0 = setup.x0
        within = ~setup.beyond_tolerance(self.ps, self.qs, x0.positions, x0.quaternions)
        missed = setup.certain(ed, self.ctx.sweep) & mask_where(within & ~displaced)
        if missed:
            return (
                "blocked",
                f"arm deflected past {', '.join(names_of(missed, list(setup.names)))} (its commanded sweep passes through)",
            )
        return None, ""
