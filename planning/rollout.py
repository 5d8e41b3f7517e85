"""MuJoCo transition model: Simulate(X, q_e) -> (X', A_e, B_e) | failure (DESIGN.md, "Rollout of an edge").

One rollout: reset the data completely (``mj_resetData``: no warm start survives between
rollouts), robot at rest at q_u, objects at rest at X. Physics step k starts from the state at
t_k, so its position targets are the Ruckig-timed edge sample q_d(t_k) plus a feed-forward
offset (kv qd_d + tau_ID) / kp, tau_ID the arm's inverse dynamics along the reference: the
actuators' PD then acts about the reference, and the free arm tracks the commanded path within
0.25 mm (measured; without it, it lags by up to a centimetre at the link tips). After the edge's
duration the arm holds q_v until every object is at rest, however long that takes; the cap
(``settle_cap``, 20 s) is a safety net. From 50 ms after the edge's end (the arm has stopped) the
settle phase runs at ``settle_timestep`` (4 ms): the same verdicts at about 28 % less CPU per
rollout (docs/transition.md, which also has the measurements of noslip and island sleeping).

Free prefix (``skip_free_prefix``, on by default): the commanded sweep before the first sample
that comes within the shortcut margin of an object at X cannot touch anything, and the free arm
stays within ``free_deviation`` of its command, so the physics starts there with the arm on its
reference state (position and velocity) and the objects at rest. The outcome is not bit-equal to
the full rollout (the arm starts without its 0.2 mm tracking error) but differs less than a 20 um
nudge of the scene does (docs/measurements.md). Replays use the same model, so what is planned is what is replayed.

Per step the hot loop only sets ctrl, steps, and copies qpos, qvel and sensordata into
preallocated chunk buffers; robot-object contacts come from one MuJoCo contact sensor per
object (robot subtree vs the object: number of contacts, smallest distance), so no Python
touches the contact list. Every ``check_interval`` steps the chunk is checked with vectorised
numpy, so "at some time during the edge" is evaluated at every physics step.

Outcome: ``direct`` = displaced objects with a robot contact at some step of the rollout,
``cascade`` = the other displaced ones, where displaced = out of tolerance of the episode-start
pose X0 at some step *and* moved beyond the snap threshold from the edge-start pose at some step;
an object already out of tolerance of X0 when the edge starts (paid already) counts only when it
moves out of tolerance of its edge-start pose, so its sub-tolerance jostling changes no set.

Decisions (all thresholds in ``RolloutOptions``):
- *blocked*: the arm is really stopped: some point of some robot link stays farther than
  ``blocked_deviation`` (2 cm) from where the commanded configuration puts it for
  ``blocked_duration`` (0.2 s), or is ever farther than ``blocked_peak`` (6 cm). An impact
  transient (a 2.5 kg box hit at full speed: 2.2 cm for 80 ms, then pushed) is not blocked.
  Screened every step with the cheap bound ``R @ |q - q_d|`` (``RobotSweep.deviation_weights``)
  and decided exactly on the link hulls' vertices. The certain-displacement shrink still assumes
  2 cm (``max_deviation``) and ``contact_slack``: a transition whose deviation went beyond 2 cm or
  whose penetration beyond the slack, and that leaves a certain-labelled object within tolerance
  undisplaced, is blocked too (the arm was pushed around the object), so the labels stay sound.
  With ``force_limit`` set, a robot-object contact force above it is blocked as well (the
  Franka's reflex; the same value sets its collision thresholds). Every rollout reports its peak
  robot-object contact force (``Transition.peak_force``, from one net-force contact sensor per object).
- *left_workspace*: an object's origin leaves ``scene.workspace`` at any step.
- *fell_off_support*: at a check, an object's lowest point lies more than ``fall_drop``
  (default 2 cm) below its lowest point at the episode start. A toppled bottle keeps its lowest
  point on the table, so toppling is a displacement, not a failure; dropping off the table
  (or off another object it stood on) is a failure.
- *never_disturb*: such an object is displaced on this edge.
- *unsettled*: some object still moves faster than the settle speeds at the safety cap; the
  detail names the objects and their speeds.
- *snap*: an object whose final pose is within ``snap_position`` / ``snap_rotation`` of its pose
  at the edge's start keeps that pose exactly, so untouched objects never split states.
"""

from __future__ import annotations

import copy
import time
import warnings
import zlib
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from casco_robot.control import ArmController
from casco_robot.geometry import normalize_quaternion
from casco_robot.objectsets import mask_where, names_of
from casco_robot.scene import Arrangement, Scene
from casco_robot.timing import time_edge
from casco_robot.world import World
from planning.batch import RUNNING, RolloutCancelled, Task, ThreadPool
from planning.rollout_options import RolloutError, RolloutOptions, RolloutStats
from planning.sweep import RobotSweep
from planning.transition import Edge, Transition

# RolloutOptions, RolloutStats and RolloutError live in planning.rollout_options; importable from here too.
__all__ = [
    "MujocoTransitionModel",
    "RolloutError",
    "RolloutOptions",
    "RolloutStats",
    "nudge_arrangement",
    "random_nudge",
]


def nudge_arrangement(x: Arrangement, shift: np.ndarray, turn: np.ndarray) -> Arrangement:
    """Each object moved by ``shift[i]`` (m, horizontal) and turned by ``turn[i]`` (rad) about the vertical
    through its origin: a nudge of the scene, not a displacement."""
    c, s = np.cos(turn / 2), np.sin(turn / 2)
    w, a, b, z = (x.quaternions[:, i] for i in range(4))
    q = np.stack([c * w - s * z, c * a - s * b, c * b + s * a, c * z + s * w], axis=1)  # yaw(turn) * q
    p = x.positions.copy()
    p[:, :2] += shift
    return Arrangement(p, q)


def random_nudge(n: int, shift: float, turn: float, rng) -> tuple[np.ndarray, np.ndarray]:
    """(shift (n, 2), turn (n,)) uniform over the disk of radius ``shift`` and over [-turn, turn]."""
    r = shift * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1), rng.uniform(-turn, turn, n)


# Speculation pays only while a rollout thread runs beside the caller's: when the threads get less than
# this share of a core (measured per speculative rollout, thread CPU / wall), the cores are busy with other
# work and speculation pauses, probing every SPECULATION_PROBE_EVERY-th request (docs/transition.md).
SPECULATION_MIN_SHARE = 0.7
SPECULATION_PROBE_EVERY = 16
_CORE_SHARE = [1.0]  # running estimate of that share in this process (the machine's, not one model's)


class _SimContext:
    """Where a rollout runs: a MuJoCo model and data, the sweep whose kinematics data the rollout's
    exact checks use, the chunk buffers and the counters it writes. The calling thread's context holds
    the transition model's own; each rollout thread owns one with a copy of the compiled model (the
    settle phase changes its timestep) and its own data, so threads share nothing they write."""

    __slots__ = (
        "model",
        "data",
        "sweep",
        "qbuf",
        "vbuf",
        "sbuf",
        "cmd_rows",
        "stats",
        "task",
        "stepper",
        "state0",
        "warm0",
        "states",
        "controls",
    )

    def __init__(self, model, data, sweep: RobotSweep, check_interval: int, stats: RolloutStats):
        import mujoco
        from mujoco import _rollout

        self.model, self.data, self.sweep, self.stats = model, data, sweep, stats
        c = check_interval
        self.qbuf = np.zeros((c, model.nq))
        self.vbuf = np.zeros((c, model.nv))
        self.sbuf = np.zeros((c, max(model.nsensordata, 1)))
        self.cmd_rows = np.empty((c, 7))  # commanded configurations of a chunk's steps
        self.task = None  # the thread task being run (its ``cancelled`` flag is checked per chunk)
        # A chunk's steps in one call to MuJoCo's rollout (in this thread, GIL released for the whole
        # chunk): from the data's full physics state and warm start, the chunk's controls, its states and
        # sensor values out; it leaves the data at the chunk's end, as stepping one by one does, bit for bit.
        self.stepper = _rollout.Rollout(nthread=0)
        ns = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.state0 = np.zeros((1, ns))
        self.warm0 = np.zeros((1, model.nv))
        self.states = np.zeros((1, c, ns))
        self.controls = np.zeros((1, c, model.nu))


class _EdgeData:
    __slots__ = ("key", "ctrl", "q_cmd", "q_end", "configs", "geom_pos", "geom_mat", "certain", "traj", "s_end")

    def __init__(self):
        self.certain = None
        self.ctrl = self.q_cmd = self.traj = self.s_end = None


class MujocoTransitionModel:
    """The transition model of one planning episode, backed by a MuJoCo World of ``scene``.

    ``vertex_configs`` (N, 7): joint configurations of the roadmap vertices; an edge is a pair
    of indices into it. ``start_arrangement`` is X0, the episode start every displacement is
    measured from (default: the scene's arrangement).
    """

    def __init__(
        self,
        scene: Scene,
        vertex_configs: np.ndarray,
        options: RolloutOptions | None = None,
        start_arrangement: Arrangement | None = None,
    ):
        import mujoco

        self._mujoco = mujoco
        self.options = options or RolloutOptions()
        self.options.validate()
        self.scene = scene
        v = np.asarray(vertex_configs, dtype=float)
        if v.ndim != 2 or v.shape[1] != 7:
            raise RolloutError(f"vertex_configs must have shape (N, 7), got {v.shape}")
        self.vertex_configs = v
        self.world = World(scene, self.options.physics)
        self._add_contact_sensors()
        w, m = self.world, self.world.model
        self.model = m
        self.data = mujoco.MjData(m)
        self.sweep = RobotSweep(w)
        self.start_arrangement = start_arrangement if start_arrangement is not None else scene.arrangement()
        self._check_arrangement(self.start_arrangement, "start_arrangement")
        self.stats = RolloutStats()
        self._cache: OrderedDict[Edge, _EdgeData] = OrderedDict()
        self._certain_labels: dict[Edge, int] = {}  # outlives the edge cache: one int per edge
        # largest vertex distance from each object's origin
        self._object_bounds = np.array([np.linalg.norm(o.local_vertices(), axis=1).max() for o in scene.objects])
        self._pool = None
        self._spec_calls = 0

        n_obj = w.num_objects
        self._n_obj = n_obj
        # Contiguous layouts let the hot loop use views instead of gathers.
        if (
            not np.array_equal(w.arm_qpos_adr, np.arange(7))
            or not np.array_equal(w.arm_actuators, np.arange(7))
            or m.nu != 7
        ):
            raise RolloutError("world layout: the arm must own qpos[0:7] and actuators 0..6")
        if n_obj and not np.array_equal(w.object_qpos_adr, 7 + 7 * np.arange(n_obj)):
            raise RolloutError("world layout: object free joints must follow the arm in qpos")
        n_robot = int(w.geom_is_robot.sum())
        if not w.geom_is_robot[:n_robot].all():
            raise RolloutError("world layout: robot geoms must have the lowest geom ids")
        self._controller = ArmController(m, self.options.feedforward)
        self._warned_free = False
        self._R = self.sweep.deviation_weights

        opt = self.options
        self._dt = float(m.opt.timestep)
        self._noslip = int(m.opt.noslip_iterations)
        # settle phase: from ``_switch_steps`` after the edge's end the step may be coarser (settle_timestep)
        self._settle_dt = float(opt.settle_timestep) if opt.settle_timestep is not None else self._dt
        self._settle_phase = opt.settle_timestep is not None or opt.settle_noslip_iterations > 0
        self._switch_steps = int(round(0.05 / self._dt)) if self._settle_phase else 0  # the arm stops within 50 ms
        self._cap_steps = self._switch_steps + int(
            round((opt.settle_cap - self._switch_steps * self._dt) / self._settle_dt)
        )
        self._main = _SimContext(m, self.data, self.sweep, opt.check_interval, self.stats)
        # MuJoCo's rollout steps a chunk from the full physics state; island sleeping keeps state outside it
        self._chunked = not opt.physics.sleep
        self._ctrl_spec = int(mujoco.mjtState.mjSTATE_CTRL)  # the controls a chunk's rollout call sets per step
        self._qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self._qvel_at = self._qpos_at + m.nq
        self._free_memo: dict[tuple[bytes, Edge], bool] = {}  # contact-free shortcut verdicts by (X key, edge)
        self._cos_rot_tol = np.cos(opt.rotation_tolerance / 2.0)
        self._cos_snap_rot = np.cos(opt.snap_rotation / 2.0)
        ws = scene.workspace
        self._ws_lower, self._ws_upper = np.array(ws.lower), np.array(ws.upper)
        self._never_disturb = np.array([o.never_disturb for o in scene.objects], dtype=bool)
        # Object points for the support check (lowest point), padded to one array.
        pts = [o.local_vertices() for o in scene.objects]
        k = max((len(p) for p in pts), default=1)
        self._obj_pts = np.array([np.concatenate([p, np.repeat(p[:1], k - len(p), axis=0)]) for p in pts]).reshape(
            n_obj, k, 3
        )
        self._start_low = self._lowest_points(self.start_arrangement.positions, self.start_arrangement.quaternions)

    # ------------------------------------------------------------------ protocol

    @property
    def num_objects(self) -> int:
        """Number of movable objects of the scene."""
        return self._n_obj

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        """Roll out ``edge`` from ``arrangement`` (objects at rest, robot at rest at the edge's first vertex).
        A speculative rollout of the same query (``speculate``) gives its result: the same transition."""
        tr = self.shortcut_answer(arrangement, edge)
        if tr is not None:
            return tr
        ed = self._edge(edge)
        if self._pool is not None:
            self._merge_finished()
            key = (arrangement.key, ed.key)
            running = self._pool.keyed.get(key)
            while running is not None and running.state == RUNNING and self._pool.run_waiting_speculation(self._main):
                self.stats.speculative += 1  # while a thread simulates this one, the caller simulates the next guesses
            task = self._pool.take(key)
            if task is not None:
                self._merge_finished()  # its counters too
                self.stats.speculative_used += 1
                return task.result
        return self._rollout(arrangement, ed)

    def shortcut_answer(self, arrangement: Arrangement, edge: Edge) -> Transition | None:
        """``simulate``'s answer when it needs no physics (shortcut enabled and the edge contact-free
        at ``arrangement``), else None. Lets a batching search fill its batches with real rollouts."""
        self._check_arrangement(arrangement, "arrangement")
        if self.options.shortcut and self._shortcut_free(arrangement, self._edge(edge)):
            self.stats.shortcuts += 1
            return Transition(arrangement, 0, 0, None, simulated=False)
        return None

    @property
    def threads(self) -> int:
        """Threads the physics may run in (the calling thread included): ``options.workers``."""
        return self.options.workers

    def speculate(self, queries: Sequence[tuple[Arrangement, Edge]], depth: int = 3) -> None:
        """Transitions the caller will likely ask for next, best first: the rollout threads simulate
        the first few that need physics (as many as keep every thread busy) while the caller goes on;
        ``simulate`` then takes their results. Speculation the caller named before and did not name
        again is dropped if it has not started. Nothing happens with one thread."""
        if self.threads < 2:
            return
        pool = self._ensure_pool()
        self._merge_finished()
        pool.withdraw_speculation()
        self._spec_calls += 1
        if _CORE_SHARE[0] < SPECULATION_MIN_SHARE and self._spec_calls % SPECULATION_PROBE_EVERY:
            return  # the rollout threads get too little of a core (other work on the cores): probe now and then
        # one running and depth - 1 queued per thread: 3 measured 0-4 % faster than 2 (shelf, tabletop 0-5)
        room = depth * pool.size - pool.speculative_in_flight()
        for x, e in queries:
            if room <= 0:
                break
            ed = self._edge(e)
            key = (x.key, ed.key)
            if pool.holds(key):
                continue
            if self.options.shortcut and self._shortcut_free(x, ed):
                continue
            if ed.ctrl is None:
                self._trajectory(ed)  # the control sequence is built here: threads only read edge data
            pool.submit(Task(lambda sim, x=x, ed=ed: self._rollout_in(sim, x, ed), key, speculative=True))
            room -= 1

    def end_speculation(self) -> None:
        """The caller needs none of the speculative transitions: drop the waiting ones, stop the running
        ones at their next chunk check (finished results are kept for a later request)."""
        if self._pool is not None:
            self._pool.cancel_speculation()
            self._merge_finished()

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        """Several (X, e) at once; with ``options.workers > 1`` the rollouts run side by side in threads
        (every ensemble member is one rollout). Results equal one-at-a-time ``simulate`` bit for bit."""
        out: list[Transition | None] = [None] * len(queries)
        todo = []
        for i, (x, e) in enumerate(queries):
            self._check_arrangement(x, f"queries[{i}] arrangement")
            out[i] = self.shortcut_answer(x, e)
            if out[i] is None:
                todo.append(i)
        if self.threads > 1 and (len(todo) > 1 or (todo and self.options.ensemble > 1)):
            self._merge_finished()
            rest = []
            for i in todo:
                task = self._pool.take((queries[i][0].key, self._edge(queries[i][1]).key)) if self._pool else None
                if task is not None:
                    self.stats.speculative_used += 1
                    out[i] = task.result
                else:
                    rest.append(i)
            members = [self._members(queries[i][0], self._edge(queries[i][1])) for i in rest]
            results = self._run_threads([(xk, self._edge(queries[i][1])) for i, xs in zip(rest, members) for xk in xs])
            k = 0
            for i, xs in zip(rest, members):
                trs = results[k : k + len(xs)]
                k += len(xs)
                out[i] = trs[0] if len(xs) == 1 else self._combine(queries[i][0], xs, trs)
        else:
            for i in todo:
                out[i] = self.simulate(*queries[i])
        return out  # type: ignore[return-value]

    def _ensure_pool(self) -> ThreadPool:
        if self._pool is None:
            contexts = []
            for _ in range(self.threads - 1):
                m = copy.copy(self.model)  # a deep copy: the settle phase writes m.opt
                sweep = copy.copy(self.sweep)
                sweep.model, sweep.data = m, self._mujoco.MjData(m)
                contexts.append(_SimContext(m, self._mujoco.MjData(m), sweep, self.options.check_interval, None))
            self._pool = ThreadPool(contexts, RolloutStats)
        return self._pool

    def _merge_finished(self) -> None:
        """Add the counters of finished thread tasks to the stats (in the calling thread: no races)."""
        if self._pool is None:
            return
        for task in self._pool.finished():
            if task.stats is not None:
                self.stats.add(task.stats)
            if task.speculative and task.result is None and task.error is None:
                self.stats.speculative_cancelled += 1
            elif task.speculative:
                self.stats.speculative += 1
            if task.speculative and task.wall > 0.005:
                # the share of a core the thread got: ~0.9-1 on free cores, ~0.5 when another process competes
                _CORE_SHARE[0] = 0.7 * _CORE_SHARE[0] + 0.3 * min(task.cpu / task.wall, 1.0)

    def _run_threads(self, queries: list[tuple[Arrangement, _EdgeData]]) -> list[Transition]:
        """Single rollouts of ``queries`` side by side: the calling thread runs the first, the rollout
        threads the others (ahead of any speculation); one not started when the caller gets to it is
        run by the caller."""
        pool = self._ensure_pool()
        for _, ed in queries:
            if ed.ctrl is None:
                self._trajectory(ed)
        tasks = [Task(lambda sim, x=x, ed=ed: self._single(x, ed, sim)) for x, ed in queries[1:]]
        for t in reversed(tasks):
            pool.submit(t, front=True)
        first = self._single(*queries[0], self._main) if queries else None
        index = {id(t): k for k, t in enumerate(tasks)}
        while (t := pool.steal(tasks)) is not None:  # the caller takes the batch's last waiting ones
            t.result = self._single(*queries[1 + index[id(t)]], self._main)
        for t in tasks:
            pool.claim(t)
        self._merge_finished()
        return ([first] if queries else []) + [t.result for t in tasks]

    def _beyond_tolerance(self, pos: np.ndarray, quat: np.ndarray, p_ref: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
        """True where an object's pose (any leading shape, last axis the objects' coordinates) is out of the
        displacement tolerance (position or rotation) of its reference pose."""
        o = self.options
        return (((pos - p_ref) ** 2).sum(-1) > o.position_tolerance**2) | (
            np.abs((quat * q_ref).sum(-1)) < self._cos_rot_tol
        )

    def certain_direct(self, edge: Edge) -> int:
        """Objects the commanded sweep of ``edge`` penetrates so deeply (with their episode-start shapes
        shrunk by the position tolerance, the rotation tolerance's chord, the largest non-failing
        robot deviation and the contact slack) that, if still within tolerance when the edge begins,
        they must be displaced on it (or the transition fails). The label depends only on the swept
        set, so (u, v) and (v, u) share it: a known reverse label is reused."""
        return self._certain(self._edge(edge), self.sweep)

    def _certain(self, ed: _EdgeData, sweep: RobotSweep) -> int:
        """``certain_direct`` of a prepared edge, computed with ``sweep``'s kinematics data (a rollout
        thread passes its own; two threads computing one label get the same value)."""
        edge = ed.key
        if ed.certain is None:
            rev = self._certain_labels.get((int(edge[1]), int(edge[0])))
            if rev is not None:
                ed.certain = rev
        if ed.certain is None:
            opt = self.options
            # Broad phase: an inner ball lies inside its robot geom's bounding sphere, so an object can be
            # labelled only if some geom's sphere comes within the object's vertex bound of its origin.
            x0 = self.start_arrangement
            rb = self.model.geom_rbound[sweep.robot_geoms]
            d2 = ((ed.geom_pos[:, :, None, :] - x0.positions[None, None]) ** 2).sum(-1)
            near = np.nonzero((d2 < (self._object_bounds[None, None, :] + rb[None, :, None]) ** 2).any(axis=(0, 1)))[0]
            ed.certain = 0
            if len(near):
                sub = sweep.certain_overlaps(
                    ed.geom_pos,
                    ed.geom_mat,
                    [self.scene.objects[i] for i in near],
                    Arrangement(x0.positions[near], x0.quaternions[near]),
                    erosion=opt.position_tolerance + opt.max_deviation + self._nudge_reach,
                    rotation_tol=opt.rotation_tolerance,
                    slack=opt.contact_slack,
                    bounds=self._object_bounds[near],
                )
                for k, i in enumerate(near):
                    if sub >> k & 1:
                        ed.certain |= 1 << int(i)
        self._certain_labels[(int(edge[0]), int(edge[1]))] = ed.certain
        return ed.certain

    def contact_free(self, arrangement: Arrangement, edge: Edge) -> bool:
        """The contact-free shortcut's verdict: the commanded sweep of ``edge`` keeps ``shortcut_margin``
        from every object at ``arrangement`` (so the rollout would be (X, 0, 0)). Counted in the stats."""
        self._check_arrangement(arrangement, "arrangement")
        return self._shortcut_free(arrangement, self._edge(edge))

    def objects_touched(self, arrangement: Arrangement, edge: Edge, margin: float = 0.0) -> int:
        """Bitmask of objects at ``arrangement`` that the commanded sweep of ``edge`` comes closer than
        ``margin`` to (geometric, no physics): the static labels of the MCR baselines."""
        self._check_arrangement(arrangement, "arrangement")
        ed = self._edge(edge)
        return self.sweep.objects_within(ed.configs, ed.geom_pos, arrangement, margin)

    def close(self) -> None:
        """Stop the rollout threads (if any were started)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ helpers

    def _add_contact_sensors(self) -> None:
        """Two MuJoCo contact sensors per object on the contacts between the robot's subtree and the object:
        (number found, smallest distance) and the net contact force (3, world frame). The hot loop then
        copies sensordata instead of scanning the contact list in Python; sensordata is (n_obj, 5) rows
        [found, dist, fx, fy, fz]. Sensors change no geom or body id, so the World's maps stay valid."""
        mujoco = self._mujoco
        w = self.world
        spec = w.spec
        for o in self.scene.objects:
            for kind, data, reduce in (("contact", 1 | 8, 1), ("force", 2, 3)):  # found|dist, mindist; force, netforce
                s = spec.add_sensor()
                s.name = f"robot_{kind}:{o.name}"
                s.type = mujoco.mjtSensor.mjSENS_CONTACT
                s.objtype = mujoco.mjtObj.mjOBJ_XBODY  # subtree
                s.objname = "panda_link0"
                s.reftype = mujoco.mjtObj.mjOBJ_BODY
                s.refname = f"obj:{o.name}"
                s.intprm[0] = data
                s.intprm[1] = reduce
                s.intprm[2] = 1  # num
        if self.options.physics.sleep:
            # the arm may fall asleep while it holds q_v: a resting arm costs nothing in the settle phase
            spec.body("panda_link1").sleep = mujoco.mjtSleepPolicy.mjSLEEP_ALLOWED
        w.model = spec.compile()
        m = w.model
        n = len(self.scene.objects)
        if m.nsensordata != 5 * n or (n and (m.sensor_adr[-1] != m.nsensordata - 3 or m.sensor_dim[0] != 2)):
            raise RolloutError(f"unexpected sensor layout: {m.nsensor} sensors, {m.nsensordata} values")

    def _check_arrangement(self, x: Arrangement, what: str) -> None:
        if not isinstance(x, Arrangement):
            raise RolloutError(f"{what} must be an Arrangement, got {type(x).__name__}")
        if len(x) != self.world.num_objects:
            raise RolloutError(f"{what} has {len(x)} poses but the scene has {self.world.num_objects} objects")

    def _edge(self, edge: Edge) -> _EdgeData:
        try:
            u, v = int(edge[0]), int(edge[1])
        except (TypeError, ValueError, IndexError):
            raise RolloutError(f"edge must be a pair of vertex indices (u, v), got {edge!r}") from None
        n = len(self.vertex_configs)
        if not (0 <= u < n and 0 <= v < n):
            raise RolloutError(f"edge {(u, v)} names a vertex outside 0..{n - 1}")
        key = (u, v)
        ed = self._cache.get(key)
        if ed is not None:
            self._cache.move_to_end(key)
            return ed
        q_u, q_v = self.vertex_configs[u], self.vertex_configs[v]
        ed = _EdgeData()
        ed.key = key
        ed.q_end = q_v.copy()
        ed.configs = self.sweep.samples(q_u, q_v, self.options.sweep_resolution)
        ed.geom_pos, ed.geom_mat = self.sweep.robot_geom_poses(ed.configs)
        self._cache[key] = ed
        if len(self._cache) > self.options.cache_size:
            self._cache.popitem(last=False)
        return ed

    def _trajectory(self, ed: _EdgeData) -> None:
        """The edge's control sequence, built on first rollout (shortcut and certain labels need only the sweep)."""
        traj = time_edge(ed.configs[0], ed.q_end, self.options.speed_factor)
        ed.ctrl, ed.q_cmd = self._controller.targets(traj)
        ed.traj = traj
        ed.s_end = traj.path_parameter((np.arange(len(ed.ctrl)) + 1) * self._dt)[
            0
        ]  # path parameter at the end of each step

    def _free_prefix_steps(self, x: Arrangement, ed: _EdgeData, sweep: RobotSweep | None = None) -> int:
        """Physics steps at the start of the edge that cannot touch an object at ``x``: the commanded
        sweep keeps the shortcut margin up to the sample before its first approach, and the free arm
        stays within ``free_deviation`` of its command, so until then the rollout is the reference
        motion with the objects at rest (0 when the edge starts near an object)."""
        if not self.options.skip_free_prefix or self._n_obj == 0 or len(ed.ctrl) == 0:
            return 0
        k = (sweep or self.sweep).first_approach(ed.configs, ed.geom_pos, x, self.shortcut_margin)
        if k == 0:
            return 0
        s_safe = (k - 1) / (len(ed.configs) - 1)
        return int(np.searchsorted(ed.s_end, s_safe, side="right"))

    @property
    def shortcut_margin(self) -> float:
        """Clearance the commanded sweep must keep: half the sampling step (every point between two
        checks is that close to a checked one), the free arm's deviation, and a clearance."""
        o = self.options
        return 0.5 * o.sweep_resolution + o.free_deviation + o.shortcut_clearance + self._nudge_reach

    @property
    def _nudge_reach(self) -> float:
        """How far an ensemble nudge can move any point of any object (0 without an ensemble): the
        shortcut margin and the certain labels' erosion include it, so both stay sound for every member."""
        o = self.options
        if o.ensemble <= 1 or self._n_obj == 0:
            return 0.0
        return o.ensemble_shift + float(self._object_bounds.max()) * 2.0 * np.sin(o.ensemble_turn / 2.0)

    def _shortcut_free(self, x: Arrangement, ed: _EdgeData) -> bool:
        """The shortcut's geometric test, remembered per (X, e): speculation tests the queries it names,
        and the search's own request then costs a look-up."""
        key = (x.key, ed.key)
        free = self._free_memo.get(key)
        if free is None:
            t0 = time.perf_counter()
            free = self.sweep.clear_of_objects(ed.configs, ed.geom_pos, x, self.shortcut_margin)
            st = self.stats
            st.shortcut_checks += 1
            st.shortcut_time += time.perf_counter() - t0
            if len(self._free_memo) >= 200_000:
                self._free_memo.clear()
            self._free_memo[key] = free
        return free

    def _lowest_points(self, positions: np.ndarray, quats: np.ndarray) -> np.ndarray:
        if self._n_obj == 0:
            return np.zeros(0)
        w, x, y, z = (quats[:, i : i + 1] for i in range(4))
        row = np.concatenate(
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1
        )  # third row of R
        return positions[:, 2] + np.einsum("okj,oj->ok", self._obj_pts, row).min(axis=1)

    # ------------------------------------------------------------------ the rollout

    def _deviation_over(
        self, sweep: RobotSweep, dev: np.ndarray, qa: np.ndarray, qc: np.ndarray, ref: list
    ) -> np.ndarray:
        """Per step of a chunk: 0 = every robot point within blocked_deviation of its commanded place,
        1 = some point beyond it, 2 = beyond blocked_peak. ``dev`` is the cheap upper bound R|q - q_d|
        (about 2x conservative); exact link-hull deviations are computed only where neither it nor the
        triangle inequality around the last exact value (``ref`` = [actual, commanded, distance])
        decides: |D(a, c) - D(a_ref, c_ref)| <= R|a - a_ref| + R|c - c_ref|."""
        opt, R = self.options, self._R
        thr, peak = opt.blocked_deviation, opt.blocked_peak
        out = np.zeros(len(dev), dtype=np.int8)
        for k in np.nonzero(dev > thr)[0]:
            if ref[0] is not None:
                slack = float(np.abs(qa[k] - ref[0]) @ R) + float(np.abs(qc[k] - ref[1]) @ R)
                lo, hi = ref[2] - slack, ref[2] + slack
                if hi <= thr:
                    continue
                if lo > thr and min(hi, dev[k]) <= peak:
                    out[k] = 1
                    continue
            exact = sweep.max_point_deviation(qa[k], qc[k])
            ref[0], ref[1], ref[2] = qa[k].copy(), qc[k].copy(), exact
            out[k] = 2 if exact > peak else int(exact > thr)
        return out

    def _rollout(self, x: Arrangement, ed: _EdgeData) -> Transition:
        """Simulate(X, e) with physics in the calling thread (one :class:`_Rollout`, or the ensemble's,
        whose members run side by side with more threads); counted in the stats."""
        if self.options.ensemble > 1 and self.threads > 1:
            xs = self._members(x, ed)
            return self._combine(x, xs, self._run_threads([(xk, ed) for xk in xs]))
        return self._rollout_in(self._main, x, ed)

    def _rollout_in(self, sim: _SimContext, x: Arrangement, ed: _EdgeData) -> Transition:
        """Simulate(X, e) with physics in the context ``sim`` (the ensemble's members one after the other)."""
        if self.options.ensemble > 1:
            xs = self._members(x, ed)
            return self._combine(x, xs, [self._single(xk, ed, sim) for xk in xs])
        return self._single(x, ed, sim)

    def _single(self, x: Arrangement, ed: _EdgeData, sim: _SimContext) -> Transition:
        """One physics rollout in the context ``sim``; timed in its stats (CPU time of this thread)."""
        if sim is self._main:
            sim.stats = self.stats  # the model's counters (a caller may have replaced them)
        t_start = time.perf_counter()
        c_start = time.thread_time()
        if ed.ctrl is None:
            self._trajectory(ed)
        tr = _Rollout(self, sim, x, ed).run()
        sim.stats.simulation_time += time.perf_counter() - t_start
        sim.stats.simulation_cpu_time += time.thread_time() - c_start
        return tr

    def _members(self, x: Arrangement, ed: _EdgeData) -> list[Arrangement]:
        """The start arrangements of the ensemble of (X, e): X, then ``ensemble - 1`` nudged copies drawn
        from a generator seeded by (X, e) (deterministic, the same in every process)."""
        opt = self.options
        xs = [x]
        if opt.ensemble > 1:
            rng = np.random.default_rng(zlib.crc32(x.key + np.asarray(ed.key, dtype="<i8").tobytes()))
            for _ in range(opt.ensemble - 1):
                xs.append(nudge_arrangement(x, *random_nudge(self._n_obj, opt.ensemble_shift, opt.ensemble_turn, rng)))
        return xs

    def _combine(self, x: Arrangement, xs: list[Arrangement], trs: list[Transition]) -> Transition:
        """The ensemble verdict (``RolloutOptions.ensemble``) from the members' rollouts (``xs[k]`` -> ``trs[k]``).
        "mode" vote: the most frequent member verdict. "union" vote: fails when most members fail (the most frequent reason, ties to the earliest member); else A and
        B are the unions over the members that did not fail, X' is the first such member's outcome with
        the objects it left unmoved at their exact poses in X, and the peak force is the largest of all."""
        members = list(zip(xs, trs))
        peak = max(tr.peak_force for _, tr in members)
        if self.options.ensemble_vote == "mode":
            votes = [(tr.direct, tr.cascade, tr.failure) for tr in trs]
            k = max(range(len(votes)), key=lambda i: (votes.count(votes[i]), -i))
            xk, tr = members[k]
            if not tr.ok:
                detail = f"{votes.count(votes[k])} of {len(votes)} ensemble rollouts: {tr.detail}"
                return Transition(None, 0, 0, tr.failure, True, detail, peak)
            return Transition(self._unnudged(x, xk, tr), tr.direct, tr.cascade, None, True, "", peak)
        failed = [tr for _, tr in members if not tr.ok]
        if 2 * len(failed) > len(members):
            reasons = [tr.failure for tr in failed]
            reason = max(reasons, key=lambda r: (reasons.count(r), -reasons.index(r)))
            first = next(tr for tr in failed if tr.failure == reason)
            detail = f"{len(failed)} of {len(members)} ensemble rollouts failed; first {reason}: {first.detail}"
            return Transition(None, 0, 0, reason, True, detail, peak)
        ok = [(xk, tr) for xk, tr in members if tr.ok]
        direct = cascade = 0
        for _, tr in ok:
            direct |= tr.direct
            cascade |= tr.cascade
        cascade &= ~direct
        xk, tr = ok[0]
        return Transition(self._unnudged(x, xk, tr), direct, cascade, None, True, "", peak)

    @staticmethod
    def _unnudged(x: Arrangement, xk: Arrangement, tr: Transition) -> Arrangement:
        """X' of the member that started at ``xk``: the objects it left unmoved (snapped to its nudged
        start) are where X has them, so an untouched object never carries a nudge into the next state."""
        if xk is x:
            return tr.arrangement
        kept = (tr.arrangement.positions == xk.positions).all(axis=1) & (
            tr.arrangement.quaternions == xk.quaternions
        ).all(axis=1)
        if kept.all():
            return x
        p, q = tr.arrangement.positions.copy(), tr.arrangement.quaternions.copy()
        p[kept], q[kept] = x.positions[kept], x.quaternions[kept]
        return Arrangement(p, q)


class _Rollout:
    """One physics rollout of one edge from one arrangement: its phases (start with the free prefix,
    chunks of physics steps each checked for every failure, settle, verdict) and what they accumulate
    (object flags in scene order, lengths in m, times in s)."""

    __slots__ = (
        "tm",
        "sim",
        "x",
        "ed",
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
        "ref",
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

    def __init__(self, tm: MujocoTransitionModel, sim: _SimContext, x: Arrangement, ed: _EdgeData):
        n_obj = tm._n_obj
        self.tm, self.x, self.ed = tm, x, ed  # the transition model, X, the edge
        self.sim = sim  # the MuJoCo model, data, buffers and stats this rollout runs in (one per thread)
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
        self.ref = [None, None, 0.0]  # last exactly evaluated deviation (actual, commanded, distance)
        self.over_time = 0.0  # s the deviation has stayed beyond blocked_deviation
        self.transient = False  # the deviation went beyond blocked_deviation at some step
        self.failure: str | None = None
        self.detail = ""
        self.calm_time = 0.0
        self.still = None  # (positions, quaternions, time) the objects have stayed within snap of
        self.settled = n_obj == 0
        self.pos_last = self.quat_last = None

    def run(self) -> Transition:
        """Simulate(X, e) with physics: start, then chunks of physics steps each checked for every
        failure (contacts, displacement, tracking, objects, settled), then the verdict."""
        x, ed = self.x, self.ed
        self._start(x, ed)
        task = self.sim.task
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

    def _start(self, x: Arrangement, ed: _EdgeData) -> None:
        """Full reset, robot at rest at q_u, objects at rest at X; with a free prefix the physics
        starts at its end, the arm on its reference state (position and velocity)."""
        tm = self.tm
        sim = self.sim
        m, d = sim.model, sim.data
        n_obj = tm._n_obj
        m.opt.timestep = tm._dt  # a previous rollout may have left the settle phase's settings
        m.opt.noslip_iterations = tm._noslip
        tm._mujoco.mj_resetData(m, d)
        q_u = ed.configs[0]
        d.qpos[:7] = q_u
        d.ctrl[:7] = q_u
        if n_obj:
            ob = d.qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)
            ob[:, :3] = x.positions
            ob[:, 3:] = x.quaternions
        self.n_traj = len(ed.ctrl)
        self.switch = self.n_traj + tm._switch_steps if tm._settle_phase else -1
        self.total = self.n_traj + tm._cap_steps
        self.dt = tm._dt
        self.step = self.first = tm._free_prefix_steps(x, ed, sim.sweep)
        if self.first:
            q0_ref, qd0_ref = (a[0] for a in ed.traj.sample(np.array([self.first * tm._dt]))[:2])
            d.qpos[:7] = q0_ref
            d.qvel[:7] = qd0_ref
        self.ps, self.qs = x.positions, x.quaternions
        if n_obj:
            x0 = tm.start_arrangement
            self.pre_out = tm._beyond_tolerance(x.positions, x.quaternions, x0.positions, x0.quaternions)

    def _time_at(self, k: int) -> float:
        """Simulated time at the end of step k (0-based count of steps done)."""
        tm = self.tm
        if self.switch < 0 or k <= self.switch:
            return k * tm._dt
        return self.switch * tm._dt + (k - self.switch) * tm._settle_dt

    def _advance(self, ed: _EdgeData) -> tuple[int, int]:
        """Up to ``check_interval`` physics steps into the chunk buffers (the edge's targets, then
        hold q_v); at the settle switch the step may become coarser. Returns (steps, first step)."""
        tm = self.tm
        sim = self.sim
        m, d, opt = sim.model, sim.data, tm.options
        step = self.step
        if step == self.switch:  # the arm has stopped: the settle phase may take a coarser step
            m.opt.timestep = self.dt = tm._settle_dt
            m.opt.noslip_iterations = opt.settle_noslip_iterations
        c = min(opt.check_interval, self.total - step, self.switch - step if step < self.switch else opt.check_interval)
        s0 = step
        qbuf, vbuf, sbuf = sim.qbuf, sim.vbuf, sim.sbuf
        ctrl_seq, q_end, n_traj = ed.ctrl, ed.q_end, self.n_traj
        if tm._chunked:
            mujoco = tm._mujoco
            k = min(max(n_traj - step, 0), c)  # steps of the chunk still on the edge's targets; then hold q_v
            u = sim.controls[0, :c]
            u[:k] = ctrl_seq[step : step + k]
            u[k:] = q_end
            mujoco.mj_getState(m, d, sim.state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            sim.warm0[0] = d.qacc_warmstart
            states = sim.states[:, :c]
            sens = sbuf[None, :c] if m.nsensordata else None
            sim.stepper.rollout(
                [m], [d], c, tm._ctrl_spec, sim.state0, sim.warm0, sim.controls[:, :c], states, sens, None
            )
            qbuf[:c] = states[0, :, tm._qpos_at : tm._qpos_at + m.nq]
            vbuf[:c] = states[0, :, tm._qvel_at : tm._qvel_at + m.nv]
            self.step = step + c
            return c, s0
        qpos, qvel, ctrl, sens = d.qpos, d.qvel, d.ctrl, d.sensordata
        step_fn = tm._mujoco.mj_step
        for j in range(c):
            if step < n_traj:
                ctrl[:] = ctrl_seq[step]
            elif step == n_traj:
                ctrl[:] = q_end
            step_fn(m, d)
            qbuf[j] = qpos
            vbuf[j] = qvel
            sbuf[j] = sens
            step += 1
        self.step = step
        return c, s0

    def _check_contacts(self, c: int, s0: int) -> bool:
        """Robot-object contacts of the chunk: which objects were touched, the deepest penetration,
        the peak contact force (blocked above ``force_limit``). True when the rollout failed."""
        tm = self.tm
        sim = self.sim
        opt, n_obj = tm.options, tm._n_obj
        self.first_touch = -1
        if n_obj:
            sb = sim.sbuf[:c].reshape(c, n_obj, 5)
            found = sb[:, :, 0] > 0.5  # (c, n_obj) robot touches object
            if found.any():
                self.touched |= found.any(axis=0)
                self.first_touch = int(np.argmax(found.any(axis=1)))
                reported = np.where(found, -sb[:, :, 1], 0.0)
                if reported.max() > self.penetration:
                    # reported depths above half the slack are re-measured geometrically
                    for j, i in np.argwhere(reported > max(self.penetration, 0.5 * opt.contact_slack)):
                        self.penetration = max(self.penetration, sim.sweep.penetration(sim.qbuf[j], int(i)))
                    small = reported <= 0.5 * opt.contact_slack
                    self.penetration = max(self.penetration, float(reported[small].max(initial=0.0)))
                f2 = (sb[:, :, 2:5] ** 2).sum(-1)
                chunk_peak = float(np.sqrt(f2.max()))
                if chunk_peak > self.peak_force:
                    self.peak_force = chunk_peak
                    if opt.force_limit is not None and self.peak_force > opt.force_limit:
                        k, i = np.unravel_index(int(np.argmax(f2)), f2.shape)
                        self.failure, self.detail = (
                            "blocked",
                            f"robot-object contact force {self.peak_force:.0f} N on {tm.scene.objects[int(i)].name!r} > limit {opt.force_limit:.0f} N at t={self._time_at(s0 + int(k) + 1):.3f} s",
                        )
                        return True
        if s0 == self.first:
            self.start_overlap = self.first_touch == 0
        return False

    def _track_displacement(self, c: int) -> None:
        """Displaced at some step of the chunk = out of tolerance of the episode-start pose X0, and
        moved beyond the snap threshold from the edge-start pose."""
        tm = self.tm
        sim = self.sim
        n_obj = tm._n_obj
        if not n_obj:
            return
        opt = tm.options
        p0, q0 = tm.start_arrangement.positions, tm.start_arrangement.quaternions
        obj = sim.qbuf[:c, 7 : 7 + 7 * n_obj].reshape(c, n_obj, 7)
        pos, quat = obj[:, :, :3], obj[:, :, 3:]
        self.out_tol |= tm._beyond_tolerance(pos, quat, p0, q0).any(axis=0)
        dps = ((pos - self.ps) ** 2).sum(-1)
        dqs = np.abs((quat * self.qs).sum(-1))
        self.moved |= ((dps > opt.snap_position**2) | (dqs < tm._cos_snap_rot)).any(axis=0)
        if self.pre_out.any():
            self.moved_far |= ((dps > opt.position_tolerance**2) | (dqs < tm._cos_rot_tol)).any(axis=0)
        self.pos_last, self.quat_last = pos[-1], quat[-1]

    def _check_tracking(self, ed: _EdgeData, c: int, s0: int) -> bool:
        """Deviation of the arm from its commanded path: the free arm's deviation before the first
        contact (the shortcut margin's assumption) and *blocked* (sustained or peak deviation).
        True when the rollout failed."""
        tm = self.tm
        sim = self.sim
        opt = tm.options
        qbuf, cmd_rows = sim.qbuf, sim.cmd_rows
        a, b = s0, min(s0 + c, self.n_traj)
        if b > a:
            cmd_rows[: b - a] = ed.q_cmd[a:b]
        cmd_rows[max(b - a, 0) : c] = ed.q_end
        dev = np.abs(qbuf[:c, :7] - cmd_rows[:c]) @ tm._R
        if not self.contact_seen:
            upto = c if self.first_touch < 0 else self.first_touch
            if upto:
                self.free_dev = max(self.free_dev, float(dev[:upto].max()))
            self.contact_seen = self.first_touch >= 0
        if self.over_time > 0.0 or dev.max() > opt.blocked_deviation:
            over = tm._deviation_over(sim.sweep, dev, qbuf[:c, :7], cmd_rows[:c], self.ref)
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

    def _check_objects(self, c: int) -> bool:
        """Object failures at the chunk's end: fell off its support, left the workspace, a
        never_disturb object displaced. True when the rollout failed."""
        tm = self.tm
        sim = self.sim
        if not tm._n_obj:
            return False
        objects, pos = tm.scene.objects, self.pos_last
        low = tm._lowest_points(pos, self.quat_last)
        fell = low < tm._start_low - tm.options.fall_drop
        if fell.any():
            i = int(np.argmax(fell))
            self.failure, self.detail = (
                "fell_off_support",
                f"object {objects[i].name!r} dropped {(tm._start_low[i] - low[i]) * 100:.1f} cm below its support",
            )
            return True
        obj = sim.qbuf[:c, 7 : 7 + 7 * tm._n_obj].reshape(c, tm._n_obj, 7)
        outside = ((obj[:, :, :3] < tm._ws_lower) | (obj[:, :, :3] > tm._ws_upper)).any(axis=(0, 2))
        if outside.any():
            i = int(np.argmax(outside))
            self.failure, self.detail = "left_workspace", f"object {objects[i].name!r} left the workspace"
            return True
        bad = self._displaced() & tm._never_disturb
        if bad.any():
            i = int(np.argmax(bad))
            self.failure, self.detail = "never_disturb", f"never-disturb object {objects[i].name!r} displaced"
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
        tm = self.tm
        sim = self.sim
        opt, n_obj, n_traj = tm.options, tm._n_obj, self.n_traj
        if n_obj:
            if self.step > n_traj and self.over_time == 0.0:
                vel = sim.vbuf[:c, 7 : 7 + 6 * n_obj].reshape(c, n_obj, 6)
                lin2, ang2 = opt.settle_linear_speed**2, opt.settle_angular_speed**2
                calm = (((vel[:, :, :3] ** 2).sum(-1) < lin2) & ((vel[:, :, 3:] ** 2).sum(-1) < ang2)).all(axis=1)
                calm[: max(n_traj - s0, 0)] = False  # only the hold phase counts
                if calm.all():
                    self.calm_time += c * self.dt
                else:
                    self.calm_time = (c - 1 - int(np.nonzero(~calm)[0][-1])) * self.dt
                if self.calm_time >= opt.settle_window - 1e-9:
                    self.settled = True
                    return True
                if self._still_for(opt) >= opt.settle_still_window - 1e-9:
                    self.settled = True
                    return True
            elif self.step > n_traj:
                self.still = None
            return False
        return self.step >= n_traj and self._time_at(self.step) - self._time_at(n_traj) >= opt.settle_window - 1e-9

    def _still_for(self, opt) -> float:
        """Seconds every object has stayed within the snap thresholds of where it was when that began
        (checked at chunk ends; restarts when one leaves them)."""
        tm = self.tm
        now = self._time_at(self.step)
        pos, quat = self.pos_last, self.quat_last
        if self.still is not None:
            p, q, t0 = self.still
            if (((pos - p) ** 2).sum(-1) <= opt.snap_position**2).all() and (
                np.abs((quat * q).sum(-1)) >= tm._cos_snap_rot
            ).all():
                return now - t0
        self.still = (pos.copy(), quat.copy(), now)
        return 0.0

    def _verdict(self, x: Arrangement, ed: _EdgeData) -> Transition:
        """The transition: unsettled at the cap, the certain-label check of a forgiven deflection,
        then snap and the sets A_e (touched) and B_e (the other displaced ones); stats counted."""
        tm = self.tm
        sim = self.sim
        m, d, opt = sim.model, sim.data, tm.options
        n_obj, step, n_traj, first = tm._n_obj, self.step, self.n_traj, self.first
        ps, qs = self.ps, self.qs
        p0, q0 = tm.start_arrangement.positions, tm.start_arrangement.quaternions
        lin2, ang2 = opt.settle_linear_speed**2, opt.settle_angular_speed**2
        qpos, qvel = d.qpos, d.qvel
        failure, detail = self.failure, self.detail
        if failure is None and not self.settled:
            vel = qvel[7 : 7 + 6 * n_obj].reshape(n_obj, 6)
            lin, ang = np.linalg.norm(vel[:, :3], axis=1), np.linalg.norm(vel[:, 3:], axis=1)
            moving = [
                f"{tm.scene.objects[i].name} ({lin[i] * 1e3:.1f} mm/s, {ang[i]:.2f} rad/s)"
                for i in np.nonzero((lin**2 >= lin2) | (ang**2 >= ang2))[0]
            ]
            failure, detail = (
                "unsettled",
                f"still moving {opt.settle_cap:.1f} s after the edge: {', '.join(moving) or 'calm for less than the settle window'}",
            )
        pos_end = qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)[:, :3].copy()
        quat_end = (
            normalize_quaternion(qpos[7 : 7 + 7 * n_obj].reshape(n_obj, 7)[:, 3:].copy()) if n_obj else np.zeros((0, 4))
        )
        m.opt.timestep = tm._dt
        m.opt.noslip_iterations = tm._noslip
        st = sim.stats
        st.rollouts += 1
        st.physics_steps += step - first
        st.skipped_steps += first
        st.settle_steps += max(step - max(n_traj, first), 0)
        st.settle_time += max(self._time_at(step) - self._time_at(max(n_traj, first)), 0.0)
        st.max_free_deviation = max(st.max_free_deviation, self.free_dev)
        st.max_peak_force = max(st.max_peak_force, self.peak_force)
        if self.free_dev > opt.free_deviation and not tm._warned_free:
            # the shortcut's margin assumes the free arm stays this close to its path
            tm._warned_free = True
            warnings.warn(
                f"free-arm deviation {self.free_dev * 1e3:.2f} mm exceeds RolloutOptions.free_deviation "
                f"{opt.free_deviation * 1e3:.2f} mm: the contact-free shortcut's margin is too small for this robot/speed",
                RuntimeWarning,
                stacklevel=4,
            )
        displaced = self._displaced()
        if failure is None and (self.transient or self.penetration > opt.contact_slack) and n_obj:
            # A forgiven transient deflected the arm beyond the bound the certain labels assume (or a hard impact
            # pressed deeper than their contact slack): an object the commanded sweep passes through that is still
            # within tolerance and was not displaced means the arm was pushed around it, i.e. stopped on its path
            # (keeps certain_direct sound).
            within = ~tm._beyond_tolerance(ps, qs, p0, q0)
            missed = tm._certain(ed, sim.sweep) & mask_where(within & ~displaced)
            if missed:
                failure, detail = (
                    "blocked",
                    f"arm deflected past {', '.join(names_of(missed, [o.name for o in tm.scene.objects]))} (its commanded sweep passes through)",
                )
        if failure is None and not self.start_overlap:  # an overlap the edge starts in is not the contact model's doing
            st.max_penetration = max(st.max_penetration, self.penetration)
        if failure is not None:
            st.failures[failure] = st.failures.get(failure, 0) + 1
            return Transition(None, 0, 0, failure, True, detail, self.peak_force)
        # snap: objects that ended (almost) where the edge started keep their exact pose
        dps = ((pos_end - ps) ** 2).sum(-1)
        dqs = np.abs((quat_end * qs).sum(-1))
        keep = (dps <= opt.snap_position**2) & (dqs >= tm._cos_snap_rot)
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
