"""MuJoCo transition model: Simulate(X, q_e) -> (X', A_e, B_e) | failure (DESIGN.md, "Rollout of an edge").

One rollout: reset the data completely (``mj_resetData``: no warm start survives between
rollouts), robot at rest at q_u, objects at rest at X. Physics step k starts from the state at
t_k, so its position targets are the Ruckig-timed edge sample q_d(t_k) plus a feed-forward
offset (kv qd_d + tau_ID) / kp, tau_ID the arm's inverse dynamics along the reference: the
actuators' PD then acts about the reference, and the free arm tracks the commanded path closely
(see docs/measurements.md#free-arm-tracking-and-contact-slack). After the edge's duration the arm
holds q_v until every object is at rest, however long that takes; the cap (``settle_cap``, 20 s) is
a safety net. From 50 ms after the edge's end (the arm has stopped) the settle phase runs at
``settle_timestep`` (4 ms; see docs/transition.md#making-the-settle-phase-cheap, also for noslip and
island sleeping).

Free prefix (``skip_free_prefix``, on by default): the commanded sweep before the first sample
that comes within the shortcut margin of an object at X cannot touch anything, and the free arm
stays within ``free_deviation`` of its command, so the physics starts there with the arm on its
reference state (position and velocity) and the objects at rest. The outcome is not bit-equal to
the full rollout (the arm starts without its tracking error) but stays within the physics' own
sensitivity (see docs/measurements.md#the-free-prefix-of-a-rollout). Replays use the same model, so
what is planned is what is replayed.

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
  transient is not blocked (see docs/transition.md#blocked--the-arm-is-really-stopped).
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
- *target_displaced*: the goal's target object (an object goal) is displaced on this edge: the
  goal's pre-grasp poses were solved for the target where X0 has it, so a plan that pushes it
  would reach a pre-grasp of a place the target left (docs/design.md, "Rollout of an edge").
- *unsettled*: some object still moves faster than the settle speeds at the safety cap; the
  detail names the objects and their speeds.
- *snap*: an object whose final pose is within ``snap_position`` / ``snap_rotation`` of its pose
  at the edge's start keeps that pose exactly, so untouched objects never split states.
"""

from __future__ import annotations

import copy
import time
from collections import OrderedDict
from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np

from casco_robot.control import ArmController
from casco_robot.scene import Arrangement, Scene
from casco_robot.timing import time_edge
from casco_robot.world import World
from planning import ensemble
from planning.batch import Task
from planning.ensemble import nudge_arrangement, random_nudge
from planning.rollout_options import RolloutError, RolloutOptions, RolloutStats
from planning.simulate import EdgeData, Rollout, RolloutContext, RolloutSetup, lowest_points
from planning.speculation import RolloutThreads
from planning.sweep import RobotSweep
from planning.transition import Edge, Transition

# RolloutOptions, RolloutStats and RolloutError live in planning.rollout_options, the nudges in
# planning.ensemble; importable from here too.
__all__ = [
    "MujocoTransitionModel",
    "RolloutError",
    "RolloutOptions",
    "RolloutStats",
    "nudge_arrangement",
    "random_nudge",
]


def goal_target(scene: Scene) -> int:
    """Scene index of the goal's target object, -1 when the goal is not an object."""
    goal = scene.goal
    if goal is None or goal.kind != "object" or goal.target is None:
        return -1
    return scene.object_index(goal.target)


def _thread_context(setup: RolloutSetup, model: Any, sweep: RobotSweep) -> RolloutContext:
    """A rollout thread's context: a copy of the compiled ``model`` (the settle phase writes its options),
    its own data and the sweep's own kinematics data."""
    mujoco = setup.mujoco
    m = copy.copy(model)  # a deep copy: the settle phase writes m.opt
    thread_sweep = copy.copy(sweep)
    thread_sweep.model, thread_sweep.data = m, mujoco.MjData(m)
    return RolloutContext.create(setup, m, mujoco.MjData(m), thread_sweep, RolloutStats())


class CertainLabels:
    """The certain labels of one model's edges (``MujocoTransitionModel.certain_direct``), one int per
    directed edge, kept beyond the edge cache. ``of`` computes a prepared edge's label with a given
    sweep's kinematics data (a rollout thread passes its own; two threads computing one label get the
    same value)."""

    def __init__(
        self,
        scene: Scene,
        x0: Arrangement,
        geom_rbound: np.ndarray,
        object_bounds: np.ndarray,
        options: RolloutOptions,
        nudge_reach: float,
    ) -> None:
        self.objects = scene.objects
        self.x0 = x0
        self.geom_rbound = np.array(geom_rbound)  # bounding sphere radius of every geom
        self.object_bounds = object_bounds  # largest vertex distance from each object's origin
        # the shrink: position tolerance, largest non-failing robot deviation, an ensemble nudge's reach
        self.erosion = options.position_tolerance + options.max_deviation + nudge_reach
        self.rotation_tol = options.rotation_tolerance
        self.slack = options.contact_slack
        self.labels: dict[Edge, int] = {}

    def of(self, ed: EdgeData, sweep: RobotSweep) -> int:
        """The certain label of the prepared edge ``ed`` (its reverse edge's when that is known)."""
        edge = ed.key
        if ed.certain is None:
            rev = self.labels.get((int(edge[1]), int(edge[0])))
            if rev is not None:
                ed.certain = rev
        if ed.certain is None:
            # Broad phase: an inner ball lies inside its robot geom's bounding sphere, so an object can be
            # labelled only if some geom's sphere comes within the object's vertex bound of its origin.
            x0 = self.x0
            rb = self.geom_rbound[sweep.robot_geoms]
            d2 = ((ed.geom_pos[:, :, None, :] - x0.positions[None, None]) ** 2).sum(-1)
            near = np.nonzero((d2 < (self.object_bounds[None, None, :] + rb[None, :, None]) ** 2).any(axis=(0, 1)))[0]
            label = 0
            if len(near):
                sub = sweep.certain_overlaps(
                    ed.geom_pos,
                    ed.geom_mat,
                    [self.objects[i] for i in near],
                    Arrangement(x0.positions[near], x0.quaternions[near]),
                    erosion=self.erosion,
                    rotation_tol=self.rotation_tol,
                    slack=self.slack,
                    bounds=self.object_bounds[near],
                )
                for k, i in enumerate(near):
                    if sub >> k & 1:
                        label |= 1 << int(i)
            ed.certain = label
        self.labels[(int(edge[0]), int(edge[1]))] = ed.certain
        return ed.certain


class MujocoTransitionModel:
    """The transition model of one planning episode, backed by a MuJoCo World of ``scene``.

    ``vertex_configs`` (N, 7): joint configurations of the roadmap vertices; an edge is a pair
    of indices into it. ``start_arrangement`` is X0, the episode start every displacement is
    measured from (default: the scene's arrangement). ``setup`` is what every rollout reads
    (:class:`~planning.simulate.RolloutSetup`); a rollout runs as a :class:`~planning.simulate.Rollout`
    in a context of its own (``_rollout_cls``: a diagnostic may install a subclass).
    """

    _rollout_cls: type[Rollout] = Rollout

    def __init__(
        self,
        scene: Scene,
        vertex_configs: np.ndarray,
        options: RolloutOptions | None = None,
        start_arrangement: Arrangement | None = None,
    ) -> None:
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
        self._cache: OrderedDict[Edge, EdgeData] = OrderedDict()
        # largest vertex distance from each object's origin
        self._object_bounds = np.array([np.linalg.norm(o.local_vertices(), axis=1).max() for o in scene.objects])
        self._n_obj = w.num_objects
        self._check_layout()
        self._controller = ArmController(m, self.options.feedforward)
        self._free_memo: dict[tuple[bytes, Edge], bool] = {}  # contact-free shortcut verdicts by (X key, edge)
        self._certain = CertainLabels(
            scene, self.start_arrangement, m.geom_rbound, self._object_bounds, self.options, self._nudge_reach
        )
        self.setup = self._rollout_setup()
        self._main = RolloutContext.create(self.setup, m, self.data, self.sweep, self.stats)
        # (the factory holds the compiled model, not this one: a dropped model is freed, and its threads stopped)
        self._threads = RolloutThreads(self.threads - 1, partial(_thread_context, self.setup, m, self.sweep))

    def _check_layout(self) -> None:
        """Contiguous layouts let the hot loop use views instead of gathers: raise RolloutError otherwise."""
        w, n_obj = self.world, self._n_obj
        if (
            not np.array_equal(w.arm_qpos_adr, np.arange(7))
            or not np.array_equal(w.arm_actuators, np.arange(7))
            or self.model.nu != 7
        ):
            raise RolloutError("world layout: the arm must own qpos[0:7] and actuators 0..6")
        if n_obj and not np.array_equal(w.object_qpos_adr, 7 + 7 * np.arange(n_obj)):
            raise RolloutError("world layout: object free joints must follow the arm in qpos")
        n_robot = int(w.geom_is_robot.sum())
        if not w.geom_is_robot[:n_robot].all():
            raise RolloutError("world layout: robot geoms must have the lowest geom ids")

    def _rollout_setup(self) -> RolloutSetup:
        """What every rollout of this model reads (the step sizes of both phases, X0's derived tables)."""
        mujoco, m, opt, scene, n_obj = self._mujoco, self.model, self.options, self.scene, self._n_obj
        dt = float(m.opt.timestep)
        # settle phase: from ``switch_steps`` after the edge's end the step may be coarser (settle_timestep)
        settle_dt = float(opt.settle_timestep) if opt.settle_timestep is not None else dt
        settle_phase = opt.settle_timestep is not None or opt.settle_noslip_iterations > 0
        switch_steps = int(round(0.05 / dt)) if settle_phase else 0  # the arm stops within 50 ms
        cap_steps = switch_steps + int(round((opt.robot.settle_cap - switch_steps * dt) / settle_dt))
        ws = scene.workspace
        # Object points for the support check (lowest point), padded to one array.
        pts = [o.local_vertices() for o in scene.objects]
        k = max((len(p) for p in pts), default=1)
        obj_pts = np.array([np.concatenate([p, np.repeat(p[:1], k - len(p), axis=0)]) for p in pts]).reshape(
            n_obj, k, 3
        )
        x0 = self.start_arrangement
        qpos_at = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        return RolloutSetup(
            options=opt,
            mujoco=mujoco,
            x0=x0,
            names=tuple(o.name for o in scene.objects),
            never_disturb=np.array([o.never_disturb for o in scene.objects], dtype=bool),
            target=goal_target(scene),
            obj_pts=obj_pts,
            start_low=lowest_points(obj_pts, x0.positions, x0.quaternions),
            ws_lower=np.array(ws.lower),
            ws_upper=np.array(ws.upper),
            deviation_weights=self.sweep.deviation_weights,
            shortcut_margin=self.shortcut_margin,
            certain=self._certain.of,
            dt=dt,
            noslip=int(m.opt.noslip_iterations),
            settle_dt=settle_dt,
            settle_phase=settle_phase,
            switch_steps=switch_steps,
            cap_steps=cap_steps,
            # MuJoCo's rollout steps a chunk from the full physics state; island sleeping keeps state outside it
            chunked=not opt.physics.sleep,
            ctrl_spec=int(mujoco.mjtState.mjSTATE_CTRL),  # the controls a chunk's rollout call sets per step
            qpos_at=qpos_at,
            qvel_at=qpos_at + m.nq,
        )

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
        tr = self._threads.speculated((arrangement.key, ed.key), self._main, self.stats)
        if tr is not None:
            return tr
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
        pool = self._threads.begin_speculation(self.stats)
        if pool is None:
            return
        # one running and depth - 1 queued per thread (see docs/measurements.md#speculation)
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
            pool.submit(Task(partial(self._rollout_in, x=x, ed=ed), key, speculative=True))
            room -= 1

    def end_speculation(self) -> None:
        """The caller needs none of the speculative transitions: drop the waiting ones, stop the running
        ones at their next chunk check (finished results are kept for a later request)."""
        self._threads.end_speculation(self.stats)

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
            self._threads.merge_finished(self.stats)
            rest = []
            for i in todo:
                out[i] = self._threads.take((queries[i][0].key, self._edge(queries[i][1]).key), self.stats)
                if out[i] is None:
                    rest.append(i)
            starts = [ensemble.members(queries[i][0], self._edge(queries[i][1]).key, self.options) for i in rest]
            results = self._run_threads([(xk, self._edge(queries[i][1])) for i, xs in zip(rest, starts) for xk in xs])
            k = 0
            for i, xs in zip(rest, starts):
                trs = results[k : k + len(xs)]
                k += len(xs)
                out[i] = trs[0] if len(xs) == 1 else ensemble.vote(queries[i][0], xs, trs, self.options.ensemble_vote)
        else:
            for i in todo:
                out[i] = self.simulate(*queries[i])
        done = [tr for tr in out if tr is not None]
        if len(done) != len(queries):
            raise RolloutError("simulate_batch left a query unanswered")
        return done

    def _run_threads(self, queries: list[tuple[Arrangement, EdgeData]]) -> list[Transition]:
        """Single rollouts of ``queries`` side by side: the calling thread runs the first, the rollout
        threads the others (ahead of any speculation); one not started when the caller gets to it is
        run by the caller."""
        for _, ed in queries:
            if ed.ctrl is None:
                self._trajectory(ed)
        jobs = [partial(self._single, x, ed) for x, ed in queries]
        return self._threads.side_by_side(jobs, self._main, self.stats)

    def certain_direct(self, edge: Edge) -> int:
        """Objects the commanded sweep of ``edge`` penetrates so deeply (with their episode-start shapes
        shrunk by the position tolerance, the rotation tolerance's chord, the largest non-failing
        robot deviation and the contact slack) that, if still within tolerance when the edge begins,
        they must be displaced on it (or the transition fails). The label depends only on the swept
        set, so (u, v) and (v, u) share it: a known reverse label is reused."""
        return self._certain.of(self._edge(edge), self.sweep)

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
        self._threads.close()

    def __enter__(self) -> MujocoTransitionModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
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

    def _edge(self, edge: Edge) -> EdgeData:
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
        configs = self.sweep.samples(q_u, q_v, self.options.sweep_resolution)
        geom_pos, geom_mat = self.sweep.robot_geom_poses(configs)
        ed = EdgeData(key, q_v.copy(), configs, geom_pos, geom_mat)
        self._cache[key] = ed
        if len(self._cache) > self.options.cache_size:
            self._cache.popitem(last=False)
        return ed

    def _trajectory(self, ed: EdgeData) -> None:
        """The edge's control sequence, built on first rollout (shortcut and certain labels need only the sweep)."""
        traj = time_edge(ed.configs[0], ed.q_end, self.options.robot.speed_factor, self.options.robot.arm)
        ed.ctrl, ed.q_cmd = self._controller.targets(traj)
        ed.traj = traj
        # path parameter at the end of each step
        ed.s_end = traj.path_parameter((np.arange(len(ed.ctrl)) + 1) * self.setup.dt)[0]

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
        return ensemble.nudge_reach(self.options, self._object_bounds)

    def _shortcut_free(self, x: Arrangement, ed: EdgeData) -> bool:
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

    # ------------------------------------------------------------------ the rollout

    def _rollout(self, x: Arrangement, ed: EdgeData) -> Transition:
        """Simulate(X, e) with physics in the calling thread (one :class:`~planning.simulate.Rollout`, or the
        ensemble's, whose members run side by side with more threads); counted in the stats."""
        if self.options.ensemble > 1 and self.threads > 1:
            xs = ensemble.members(x, ed.key, self.options)
            return ensemble.vote(x, xs, self._run_threads([(xk, ed) for xk in xs]), self.options.ensemble_vote)
        return self._rollout_in(self._main, x, ed)

    def _rollout_in(self, sim: RolloutContext, x: Arrangement, ed: EdgeData) -> Transition:
        """Simulate(X, e) with physics in the context ``sim`` (the ensemble's members one after the other)."""
        if self.options.ensemble > 1:
            xs = ensemble.members(x, ed.key, self.options)
            return ensemble.vote(x, xs, [self._single(xk, ed, sim) for xk in xs], self.options.ensemble_vote)
        return self._single(x, ed, sim)

    def _single(self, x: Arrangement, ed: EdgeData, sim: RolloutContext) -> Transition:
        """One physics rollout in the context ``sim``; timed in its stats (CPU time of this thread)."""
        if sim is self._main:
            sim.stats = self.stats  # the model's counters (a caller may have replaced them)
        t_start = time.perf_counter()
        c_start = time.thread_time()
        if ed.ctrl is None:
            self._trajectory(ed)
        tr = self._rollout_cls(sim, x, ed).run()
        sim.stats.simulation_time += time.perf_counter() - t_start
        sim.stats.simulation_cpu_time += time.thread_time() - c_start
        return tr
