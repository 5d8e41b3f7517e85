"""Plan execution with discrepancy-triggered replanning (the paper's section of that name).

For each edge of the plan the executor times the straight joint segment with the shared time
law, checks it, sends it to the backend, observes the arrangement and compares it with the
plan's prediction. When the largest object error exceeds the threshold delta (position, or
rotation), it replans from the current vertex with the observed arrangement; the objects
already displaced count as paid, so the new plan is not charged for them again. The paid set is
the union of what the observations show out of tolerance of the episode start and what the
executed edges' predicted direct/cascade sets say (an object may have been displaced and come
back within tolerance, which an observation after the edge cannot see), and of the objects an
observer reports lost (vanished from view or fell: out of tolerance whatever pose it last had).

An object the observer newly reports lost triggers a replan too (its predicted pose is a ghost
the discrepancy check cannot see past): the replan is told which objects vanished (``absent``),
so the planner's scene leaves them out rather than planning through them where they were; a
fallen object stays at the pose it was observed in. Both stay paid.

A contact can leave the arm held slightly off the vertex it was sent to; the next edge then
starts from the measured joints (a straight segment to its end vertex, timed by the same law)
as long as they are within ``resync_tolerance`` of the vertex, and the run stops otherwise.

Before the first motion the arm is moved to the plan's first vertex when it stands elsewhere,
along the straight joint segment certified free of the static obstacles (``static_check``;
refused otherwise, before anything moves), and the plan's preview (execution.safety) is logged
and handed to ``confirm`` (the real robot's question); a no moves nothing. Re-sync segments and
recovery back-offs, which no roadmap check certified either, are checked the same way before
they are sent; one that collides is not sent and the run stops.

A backend fault during an edge (the Franka's reflex, the simulated arm's tracking-error limit: the
arm was blocked by what the believed scene did not hold) is recovered up to ``max_recoveries``
times: the backend's ``recover()`` (libfranka's automatic error recovery), a timed move back to
the edge's start vertex, an observation, and a replan from that vertex in which the edge is
``blocked`` from the observed arrangement. Past the limit, or when recovery or the back-off
fails, the run stops with a fault naming the edge.

The planner is reached only through two plain things: a :class:`Plan` and a ``replan``
callable ``(current_vertex, observed_arrangement, paid_mask) -> Plan | None``, called with the
keyword arguments ``absent`` (bitmask of vanished objects) and ``blocked`` (directed edges)
only when they are not empty. Object sets are bitmasks over the scene's objects (bit i =
object i), as in :mod:`planning.transition`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NoReturn, Protocol, cast

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from casco_robot.objectsets import mask_where, names_of, pay_once_risk
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory, time_edge
from execution.backend import BackendError, RobotBackend, TrajectoryCheck, UserStopped, validate_trajectory
from execution.executor_options import ExecutorOptions
from execution.run_records import (
    EdgeRecord,
    ExecutionError,
    ExecutionReport,
    Observer,
    Plan,
    RecoveryRecord,
    Replanner,
    ReplanRecord,
    _Discrepancy,
)
from execution.safety import SegmentChecker, StartMove, plan_preview

if TYPE_CHECKING:
    from casco_robot.rerun_log import RerunLog
    from casco_robot.robot import Robot


class _Recoverable(Protocol):
    """A backend that can clear a fault (``recover()``: libfranka's automatic error recovery)."""

    def recover(self) -> None: ...


class Executor:
    """Runs plans on a backend (see the module docstring).

    ``risks``: r_i per object in scene order. ``object_names``: for reports (default "object i").
    ``rerun``: a casco_robot.rerun_log.RerunLog (robot motion, predicted vs observed, events on
    the ``time`` timeline); ``robot`` (casco_robot.robot.Robot) and ``base_T`` (4x4 world pose of
    the robot base) are needed only to log robot poses.
    ``observer(predicted, clock)``: observes the arrangement after each edge instead of the
    backend (a camera tracker, perception.tracking.CameraObserver, given the plan's prediction
    as its prior), returning an Arrangement, or an observation with ``arrangement`` and ``lost``
    (bitmask of the objects that vanished or fell; perception.tracking.Observation);
    None: ``backend.observe_arrangement()``.
    ``static_check``: checks the motions the roadmap did not certify (the move to the plan's start,
    re-sync segments, recovery back-offs) against the static obstacles before they are sent
    (execution.safety; ``planning.collision.StaticCollisionChecker``); None: they are not checked, and
    an arm away from the plan's start is refused instead of moved. ``start_check``: the move to the plan's
    start is checked with it instead (the statics and the movable objects: ``execution.safety.
    objects_as_obstacles``; that move is in no plan, so it must touch nothing); None: ``static_check``.
    ``confirm(preview)``: asked once per run, after the plan's preview (execution.safety.plan_preview)
    is logged and before the first motion; False: nothing moves (status "declined"). None: no question
    (the simulated robot).
    """

    def __init__(
        self,
        backend: RobotBackend,
        risks: Sequence[float] | np.ndarray,
        object_names: Sequence[str] | None = None,
        options: ExecutorOptions | None = None,
        rerun: RerunLog | None = None,
        robot: Robot | None = None,
        base_T: np.ndarray | None = None,
        observer: Observer | None = None,
        static_check: SegmentChecker | None = None,
        confirm: Callable[[str], bool] | None = None,
        start_check: SegmentChecker | None = None,
    ) -> None:
        self.backend = backend
        self.observer = observer
        self.static_check = static_check
        self.start_check = start_check or static_check
        self.confirm = confirm
        self.risks = np.asarray(risks, dtype=float)
        if self.risks.ndim != 1 or np.any(self.risks < 0) or not np.all(np.isfinite(self.risks)):
            raise ConfigError(f"risks must be a vector of finite values >= 0, got {risks}")
        self.object_names = (
            list(object_names) if object_names is not None else [f"object {i}" for i in range(len(self.risks))]
        )
        if len(self.object_names) != len(self.risks):
            raise ConfigError(f"{len(self.object_names)} object names for {len(self.risks)} risks")
        self.options = options or ExecutorOptions()
        self.options.validate()  # fields may have been set after construction
        self.rerun = rerun if rerun is not None and getattr(rerun, "enabled", False) else None
        self.robot = robot
        self.base_T = base_T
        self._absent = 0  # objects the latest observation reports vanished
        self._blocked: list[tuple[tuple[int, int], Arrangement]] = []  # edges a fault stopped, and from where

    def risk_of(self, mask: int) -> float:
        return pay_once_risk(mask, self.risks.tolist())

    def run(self, plan: Plan, replan: Replanner, start_arrangement: Arrangement | None = None) -> ExecutionReport:
        """Execute ``plan``; replan with ``replan`` on discrepancies, lost objects and recovered faults.
        Raises ExecutionError on a fault that is not recovered (``.report`` attached).

        ``start_arrangement``: the episode-start arrangement displacement is measured from
        (default: observed now, before moving).

        First the arm moves to the plan's start when it stands elsewhere (checked against the static
        obstacles), after the plan was shown and, with ``confirm``, confirmed. Per edge: time and check
        it, follow it, and then either handle the fault that stopped it
        (recover, back off, replan with the edge blocked) or observe, compare with the prediction
        and decide whether to go on, to replan from the edge's end vertex, or to stop.
        """
        report = self._begin(plan, start_arrangement)
        clock = self._start(plan, report)
        if report.status == "declined":
            return report
        k = 0
        while k < plan.num_edges:
            trajectory, start_offset = self._timed_edge(plan, k, report, clock)
            wall, fault = self._follow(trajectory)
            if fault is not None:
                rec = self._edge_record(plan, k, report, clock, trajectory, wall, start_offset, fault=str(fault))
                clock += trajectory.duration  # at most this long: the fault stopped it before the end
                new_plan, clock = self._handle_fault(plan, k, rec, fault, replan, report, clock)
            else:
                self._log_motion(trajectory, clock)
                clock += trajectory.duration
                observed, rec = self._observe_edge(plan, k, trajectory, wall, start_offset, report, clock)
                found = self._discrepancy(plan, k, rec, observed, report, clock)
                if found is None:  # on the prediction, or a blind backend: go on
                    k += 1
                    continue
                if k == plan.num_edges - 1:  # at the goal nothing is left to replan; the edge record keeps the error
                    self._event(clock, f"discrepancy at the goal: {found.at_goal(self.object_names)}", "WARN")
                    k += 1
                    continue
                new_plan = self._replan_on(found, rec, replan, report, clock)
            if new_plan is None:
                return report
            plan, k = new_plan, 0
        report.status = "reached_goal"
        self._finish(report, clock)
        return report

    # ------------------------------------------------------------------ the steps of an edge

    def _begin(self, plan: Plan, start_arrangement: Arrangement | None) -> ExecutionReport:
        """The report of a new run, with the episode-start arrangement (given, or observed now)."""
        self._absent = 0
        self._blocked = []
        x0: Arrangement | None
        if start_arrangement is not None:
            x0 = start_arrangement
        else:
            x0, lost0 = self._observe(None, 0.0)
            if lost0:  # not displaced by this execution; the start is what the observer has
                self._event(0.0, f"the start observation lost {names_of(lost0, self.object_names)}", "WARN")
        if x0 is not None and len(x0) != len(self.risks):
            raise ConfigError(f"start arrangement has {len(x0)} objects but {len(self.risks)} risks were given")
        return ExecutionReport(
            status="running", start_arrangement=x0, final_vertex=plan.vertices[0], final_arrangement=x0
        )

    def _start(self, plan: Plan, report: ExecutionReport) -> float:
        """Before the first motion: the move to the plan's start (when the arm stands elsewhere), the plan
        shown (Rerun) and confirmed (``confirm``), the move sent. Returns the clock after it; a refused move
        ends the run (ExecutionError), a declined confirmation leaves the report "declined"."""
        o = self.options
        start = self._start_move(plan, report)
        preview = plan_preview(
            plan.vertices,
            plan.vertex_configs,
            plan.direct,
            plan.cascade,
            self.object_names,
            o.robot.speed_factor,
            start,
            o.robot.arm,
        )
        if self.rerun is not None:
            hand = (self._tcp(start.q_from), self._tcp(start.q_to)) if start is not None else (None, None)
            self.rerun.log_start(preview, *hand)
        if self.confirm is not None and not self.confirm(preview):
            report.status, report.error = "declined", "the plan was not confirmed: the arm did not move"
            self._event(0.0, report.error, "WARN")
            self._finish(report, 0.0)
            return 0.0
        if start is None:
            return 0.0
        _, fault = self._follow(start.trajectory)
        if fault is not None:
            self._fail(report, 0.0, f"the move to the plan's start (vertex {start.vertex}) failed: {fault}", fault)
        self._log_motion(start.trajectory, 0.0)
        report.start_move, report.start_move_duration = start.distance, start.trajectory.duration
        self._event(
            start.trajectory.duration, f"moved {start.distance:.3f} rad to the plan's start, vertex {start.vertex}"
        )
        return start.trajectory.duration

    def _start_move(self, plan: Plan, report: ExecutionReport) -> StartMove | None:
        """The timed move from the measured joints to the plan's first vertex, checked against the static
        obstacles and the movable objects (``start_check``) and the limits (None: the arm stands within ``start_tolerance`` of it). A move that would
        collide, or that cannot be made, ends the run before anything moves."""
        o = self.options
        v0 = plan.vertices[0]
        q0 = plan.vertex_configs[v0]
        q_now = np.asarray(self.backend.read_joints(), dtype=float)
        off = float(np.abs(q_now - q0).max())
        if off <= o.start_tolerance:
            return None
        where = f"the robot is {off:.4f} rad from the plan's first vertex {v0} (tolerance {o.start_tolerance} rad)"
        if not o.move_to_start or self.start_check is None:
            why = "move_to_start is off" if not o.move_to_start else "no collision checker to check a move to it"
            self._refuse(report, f"{where}; {why}: move the arm to the start first")
        hint = (
            f"move the arm by hand (guiding mode) near the start configuration {np.round(q0, 3).tolist()} and run again"
        )
        hit = self.start_check.segment_collision(q_now, q0) if self.start_check is not None else None
        if hit is not None:
            self._refuse(report, f"{where}; the straight joint move to it is not sent: {hit}; {hint}")
        try:
            trajectory = time_edge(q_now, q0, o.start_move_speed, o.robot.arm)
            validate_trajectory(trajectory, q_now, o.check)
        except CascoError as e:
            self._refuse(report, f"{where}; the move to it is refused: {e}; {hint}", e)
        return StartMove(v0, q_now, q0, trajectory, o.start_move_speed)

    def _timed_edge(self, plan: Plan, k: int, report: ExecutionReport, clock: float) -> tuple[EdgeTrajectory, float]:
        """Edge ``k`` timed by the shared law and checked, from the measured joints when a contact held the arm
        off its start vertex; and that offset (0 when timed from the vertex). Ends the run on a refusal."""
        o = self.options
        u, v = plan.edge(k)
        q_meas = self.backend.read_joints()
        start_off = float(np.abs(q_meas - plan.vertex_configs[u]).max())
        if start_off > o.resync_tolerance:
            report.status = "fault"
            report.error = f"edge {u}->{v} refused: the arm is {start_off:.4f} rad from its start vertex {u} (re-sync tolerance {o.resync_tolerance} rad)"
            self._event(clock, report.error, "ERROR")
            self._finish(report, clock)
            raise ExecutionError(report.error, report)
        # an arm held off its vertex by a contact starts the edge where it is (a step command is refused)
        resync = start_off > 0.5 * (o.check or TrajectoryCheck()).start_tolerance
        if resync:
            self._event(
                clock,
                f"edge {u}->{v}: starting from the measured joints, {start_off:.4f} rad off vertex {u}",
                "WARN",
            )
        if resync:
            self._check_segment(
                report,
                clock,
                q_meas,
                plan.vertex_configs[v],
                f"edge {u}->{v} refused: its re-sync segment from the measured joints",
            )
        try:
            q_from = q_meas if resync else plan.vertex_configs[u]
            trajectory = time_edge(q_from, plan.vertex_configs[v], o.robot.speed_factor, o.robot.arm)
            # Checked here too, so a bad edge is refused before the backend is even asked.
            validate_trajectory(trajectory, q_meas, o.check)
        except CascoError as e:
            report.status, report.error = "fault", f"edge {u}->{v} refused: {e}"
            self._finish(report, clock)
            raise ExecutionError(report.error, report) from e
        return trajectory, (start_off if resync else 0.0)

    def _follow(self, trajectory: EdgeTrajectory) -> tuple[float, CascoError | None]:
        """Send ``trajectory`` to the backend: the wall time it took, and the fault that stopped it (None: done)."""
        wall0 = time.perf_counter()
        try:
            self.backend.follow(trajectory)
        except (BackendError, CascoError) as e:
            return time.perf_counter() - wall0, e
        return time.perf_counter() - wall0, None

    def _edge_record(
        self,
        plan: Plan,
        k: int,
        report: ExecutionReport,
        start_time: float,
        trajectory: EdgeTrajectory,
        wall: float,
        start_offset: float,
        lost: int = 0,
        fault: str | None = None,
    ) -> EdgeRecord:
        """The record of edge ``k`` as the next execution edge, without observation errors yet."""
        return EdgeRecord(
            len(report.edges),
            plan.edge(k),
            start_time,
            trajectory.duration,
            wall,
            math.nan,
            math.nan,
            -1,
            plan.direct[k] | plan.cascade[k],
            start_offset=start_offset,
            lost=lost,
            fault=fault,
        )

    def _handle_fault(
        self,
        plan: Plan,
        k: int,
        rec: EdgeRecord,
        fault: CascoError,
        replan: Replanner,
        report: ExecutionReport,
        clock: float,
    ) -> tuple[Plan | None, float]:
        """A fault stopped edge ``k``: recover and replan with the edge blocked (the new plan, or None when the
        run ended; and the clock), or end the run with a fault when it cannot be recovered."""
        o = self.options
        u, v = plan.edge(k)
        error = f"backend failed on edge {u}->{v} (execution edge {rec.index}): {fault}"
        if isinstance(fault, UserStopped):
            self._fail(report, clock, f"{error}; a user stop ends the run (it is never recovered automatically)", fault)
        if not self._recoverable(fault, report):
            if isinstance(fault, BackendError) and len(report.recoveries) >= o.max_recoveries > 0:
                error += f"; the {o.max_recoveries} allowed recoveries are used up"
            self._fail(report, clock, error, fault)
        report.edges.append(rec)
        return self._recover(plan, k, rec, str(fault), replan, report, clock)

    def _observe_edge(
        self,
        plan: Plan,
        k: int,
        trajectory: EdgeTrajectory,
        wall: float,
        start_offset: float,
        report: ExecutionReport,
        clock: float,
    ) -> tuple[Arrangement | None, EdgeRecord]:
        """After edge ``k`` ended at ``clock``: its predicted sets counted, the arrangement observed (None: blind
        backend) and the edge recorded."""
        report.final_vertex = plan.vertices[k + 1]
        report.predicted_paid |= plan.direct[k] | plan.cascade[k]
        observed, lost = self._observe(plan.predicted[k], clock)
        rec = self._edge_record(plan, k, report, clock - trajectory.duration, trajectory, wall, start_offset, lost)
        report.edges.append(rec)
        return observed, rec

    def _discrepancy(
        self,
        plan: Plan,
        k: int,
        rec: EdgeRecord,
        observed: Arrangement | None,
        report: ExecutionReport,
        clock: float,
    ) -> _Discrepancy | None:
        """Compare the observation after edge ``k`` with the prediction (errors into ``rec``): what is off by more
        than delta or newly lost, or None when nothing is (or there is no observation: open loop)."""
        o = self.options
        u, v = plan.edge(k)
        if observed is None:  # blind backend: follow the plan open loop
            self._event(clock, f"edge {u}->{v}: no observation, continuing open loop", "WARN")
            return None
        newly_lost = self._account(report, observed, rec.lost, clock, f"after edge {u}->{v}")
        predicted = plan.predicted[k]
        if len(observed) != len(predicted):
            report.status, report.error = (
                "fault",
                f"observation after edge {u}->{v} has {len(observed)} objects, the plan predicts {len(predicted)}",
            )
            self._finish(report, clock)
            raise ExecutionError(report.error, report)
        dp, dr = observed.deviation(predicted)
        worst = int(np.argmax(np.maximum(dp / o.discrepancy_position, dr / o.discrepancy_rotation))) if len(dp) else -1
        rec.position_error = float(dp.max(initial=0.0))
        rec.rotation_error = float(dr.max(initial=0.0))
        rec.worst_object = worst
        if self.rerun is not None:
            self.rerun.log_predicted_vs_observed(clock, predicted, observed)
            self.rerun.log_arrangement(observed)
        off_prediction = worst >= 0 and (dp[worst] > o.discrepancy_position or dr[worst] > o.discrepancy_rotation)
        if not off_prediction and not newly_lost:
            return None
        return _Discrepancy(observed, worst, dp, dr, bool(off_prediction), newly_lost)

    def _replan_on(
        self,
        found: _Discrepancy,
        rec: EdgeRecord,
        replan: Replanner,
        report: ExecutionReport,
        clock: float,
    ) -> Plan | None:
        """Discrepancy above delta, or objects lost, before the goal: replan from the edge's end vertex with what
        is already displaced as paid (the new plan), or stop at the replan limit (None, the report finished)."""
        o = self.options
        u, v = rec.edge
        if len([r for r in report.replans if r.cause != "blocked"]) >= o.max_replans:
            report.status = "replan_limit"
            report.error = f"discrepancy after edge {u}->{v} ({found.at_limit(self.object_names)}) but the {o.max_replans} allowed replans are used up"
            self._event(clock, report.error, "ERROR")
            self._finish(report, clock)
            return None
        worst, dp, dr = found.worst, found.position, found.rotation
        rp = ReplanRecord(
            rec.index,
            v,
            worst,
            self.object_names[worst] if worst >= 0 else "",
            float(dp[worst]) if worst >= 0 else 0.0,
            float(dr[worst]) if worst >= 0 else 0.0,
            0,
            None,
            0.0,
            cause="discrepancy" if found.off_prediction else "lost",
            lost_names=tuple(names_of(found.newly_lost, self.object_names)),
        )
        return self._replan(replan, rp, found.observed, report, clock)

    # ------------------------------------------------------------------ replanning and recovery

    def _account(self, report: ExecutionReport, observed: Arrangement, lost: int, clock: float, when: str) -> int:
        """Fold an observation into the report (displaced, lost); the newly lost objects' bitmask."""
        o = self.options
        report.final_arrangement = observed
        report.observed_edges += 1
        x0 = report.start_arrangement
        if x0 is not None and len(observed) == len(x0):
            report.displaced |= mask_where(
                observed.displaced_mask(x0, o.displacement_position, o.displacement_rotation)
            )
        newly = lost & ~report.lost
        if newly:
            self._event(clock, f"{when}: lost {names_of(newly, self.object_names)} (counted displaced)", "WARN")
        report.lost |= lost
        report.displaced |= lost  # a vanished or fallen object left its tolerance: paid
        return newly

    def _blocked_here(self, observed: Arrangement) -> tuple[tuple[int, int], ...]:
        """The edges a fault stopped from an arrangement the observation is still within delta of."""
        o = self.options
        out = []
        for e, x in self._blocked:
            if len(x) == len(observed) and e not in out:
                dp, dr = observed.deviation(x)
                if dp.max(initial=0.0) <= o.discrepancy_position and dr.max(initial=0.0) <= o.discrepancy_rotation:
                    out.append(e)
        return tuple(out)

    def _replan(
        self, replan: Replanner, rp: ReplanRecord, observed: Arrangement, report: ExecutionReport, clock: float
    ) -> Plan | None:
        """Call the replanner (recording ``rp``); the new plan, or None with the report finished."""
        v = rp.vertex
        rp.paid = report.displaced | report.predicted_paid
        rp.absent = self._absent
        rp.blocked = self._blocked_here(observed)
        extra: dict[str, int | tuple[tuple[int, int], ...]] = {}
        if rp.absent:
            extra["absent"] = rp.absent
        if rp.blocked:
            extra["blocked"] = rp.blocked
        self._event(
            clock,
            f"replanning at vertex {v}: {rp.reason}; paid {names_of(rp.paid, self.object_names)}"
            + (f"; left out of the planner's scene: {names_of(rp.absent, self.object_names)}" if rp.absent else ""),
            "WARN",
        )
        wall0 = time.perf_counter()
        try:
            new_plan = replan(v, observed, rp.paid, **extra)
            why = "found no plan"
        except CascoError as e:  # a replanner's refusal (the target vanished, ...) ends the run like no plan
            new_plan, why = None, f"refused: {e}"
        rp.wall_time = time.perf_counter() - wall0
        rp.new_plan_edges = None if new_plan is None else new_plan.num_edges
        report.replans.append(rp)
        if self.rerun is not None:
            self.rerun.log_replan(clock, rp, self.object_names)
        if new_plan is None:
            report.status, report.error = "no_plan", f"replanner {why} from vertex {v} after: {rp.reason}"
            self._event(clock, report.error, "ERROR")
            self._finish(report, clock)
            return None
        if new_plan.vertices[0] != v:
            report.status, report.error = (
                "fault",
                f"replanner returned a plan starting at vertex {new_plan.vertices[0]}, not at the current vertex {v}",
            )
            self._finish(report, clock)
            raise ExecutionError(report.error, report)
        return new_plan

    def _recoverable(self, error: Exception, report: ExecutionReport) -> bool:
        return (
            isinstance(error, BackendError)
            and callable(getattr(self.backend, "recover", None))
            and len(report.recoveries) < self.options.max_recoveries
        )

    def _recover(
        self, plan: Plan, k: int, rec: EdgeRecord, fault: str, replan: Replanner, report: ExecutionReport, clock: float
    ) -> tuple[Plan | None, float]:
        """After a fault on edge ``k``: recover the backend, back off to the edge's start vertex, observe,
        and replan from it with the edge blocked. Returns (new plan or None when the run ended, clock)."""
        o, b = self.options, self.backend
        u, v = plan.edge(k)
        q_u = plan.vertex_configs[u]
        self._event(clock, f"fault on edge {u}->{v}: {fault}; recovering", "WARN")

        try:
            cast(_Recoverable, b).recover()  # _recoverable: the backend has one
        except CascoError as e:
            self._fail(report, clock, f"backend failed on edge {u}->{v} ({fault}) and did not recover: {e}", e)
        q_stop = np.asarray(b.read_joints(), dtype=float)
        back = float(np.abs(q_stop - q_u).max())
        duration = 0.0
        if back > 0.5 * (o.check or TrajectoryCheck()).start_tolerance:
            self._check_segment(
                report, clock, q_stop, q_u, f"after a fault on edge {u}->{v} ({fault}) the back-off to vertex {u}"
            )
            try:
                # the straight joint segment back to q_u, timed by the shared law (what was executed, reversed)
                trajectory = time_edge(q_stop, q_u, o.robot.speed_factor, o.robot.arm)
                validate_trajectory(trajectory, q_stop, o.check)
                b.follow(trajectory)
            except CascoError as e:
                msg = f"after a fault on edge {u}->{v} ({fault}) the arm could not back off to vertex {u}: {e}"
                self._fail(report, clock, msg, e)
            self._log_motion(trajectory, clock)
            duration = trajectory.duration
        clock += duration
        rcv = RecoveryRecord(rec.index, (u, v), fault, q_stop, back, duration)
        report.recoveries.append(rcv)
        report.final_vertex = u
        if self.rerun is not None:
            self.rerun.log_recovery(clock, rcv, self._tcp(q_stop), self._tcp(q_u))
        self._event(
            clock, f"recovered: backed off {back:.3f} rad to vertex {u} in {duration:.2f} s; edge {u}->{v} blocked"
        )
        prior = report.final_arrangement if report.final_arrangement is not None else plan.predicted[k]
        observed, lost = self._observe(prior, clock)
        if observed is None:  # blind: replan on the belief, the edge still blocked
            observed = prior
        else:
            rec.lost = lost
            self._account(report, observed, lost, clock, f"after backing off from edge {u}->{v}")
            if self.rerun is not None:
                self.rerun.log_arrangement(observed)
        self._blocked.append(((u, v), observed))
        rp = ReplanRecord(rec.index, u, -1, "", 0.0, 0.0, 0, None, 0.0, cause="blocked")
        return self._replan(replan, rp, observed, report, clock), clock

    def _check_segment(
        self, report: ExecutionReport, clock: float, q_from: np.ndarray, q_to: np.ndarray, what: str
    ) -> None:
        """A motion the roadmap did not certify (``what``), checked against the static obstacles before it is
        sent: one that collides is not sent, and the run stops with the arm where it is."""
        if self.static_check is None:
            return
        hit = self.static_check.segment_collision(q_from, q_to)
        if hit is not None:
            self._fail(report, clock, f"{what} is not sent: {hit}; the arm stays where it is (move it clear by hand)")

    def _tcp(self, q: np.ndarray) -> np.ndarray | None:
        """The hand's world position at ``q`` (None without a robot model)."""
        if self.robot is None:
            return None
        T = self.robot.fk(np.asarray(q, dtype=float))
        if self.base_T is not None:
            T = np.asarray(self.base_T) @ T
        return T[:3, 3]

    # ------------------------------------------------------------------ helpers

    def _observe(self, predicted: Arrangement | None, clock: float) -> tuple[Arrangement | None, int]:
        """The observed arrangement (None: blind backend) and the bitmask of objects the observer lost;
        of those, the ones that vanished (no pose to plan on: the replan's scene leaves them out) are
        kept in ``self._absent`` for the next replan."""
        out = self.observer(predicted, clock) if self.observer is not None else self.backend.observe_arrangement()
        if out is None or isinstance(out, Arrangement):
            if out is not None:
                self._absent = 0
            return out, 0
        lost = int(out.lost)
        self._absent = int(getattr(out, "vanished", 0)) & lost
        return out.arrangement, lost

    def _finish(self, report: ExecutionReport, clock: float) -> None:
        report.execution_time = clock
        report.displaced_names = names_of(report.displaced, self.object_names)
        report.realized_risk = self.risk_of(report.displaced)
        self._event(
            clock,
            f"execution {report.status}: {len(report.edges)} edges, {len(report.replans)} replans, displaced {report.displaced_names}, realized risk {report.realized_risk:g}",
        )

    def _fail(self, report: ExecutionReport, clock: float, message: str, cause: Exception | None = None) -> NoReturn:
        """End the run on a fault that is not recovered, or on a user stop (status "user_stop", wherever it came):
        stop the arm, log, finish the report, raise."""
        report.status = "user_stop" if isinstance(cause, UserStopped) else "fault"
        report.error = message
        self._safe_stop()
        self._event(clock, message, "ERROR")
        self._finish(report, clock)
        raise ExecutionError(message, report) from cause

    def _refuse(self, report: ExecutionReport, message: str, cause: Exception | None = None) -> NoReturn:
        """End the run before the first motion (nothing moved): log, finish the report, raise."""
        report.status, report.error = "fault", message
        self._event(0.0, message, "ERROR")
        self._finish(report, 0.0)
        raise ExecutionError(message, report) from cause

    def _safe_stop(self) -> None:
        try:
            self.backend.stop()
        except CascoError:
            pass  # the fault being reported is the one that matters

    def _event(self, clock: float, text: str, level: str = "INFO") -> None:
        if self.rerun is not None:
            self.rerun.log_event(clock, text, level)

    def _log_motion(self, trajectory: EdgeTrajectory, clock: float) -> None:
        if self.rerun is None or self.robot is None:
            return
        t = trajectory.times(self.options.log_rate_hz)
        q = trajectory.sample(t)[0]
        for tk, qk in zip(t, q):
            self.rerun.at_time(clock + float(tk))
            self.rerun.log_robot(self.robot, qk, self.base_T)
