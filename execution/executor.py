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
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NoReturn, Protocol, cast

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from casco_robot.objectsets import mask_where, names_of, pay_once_risk
from casco_robot.scene import Arrangement
from casco_robot.timing import EdgeTrajectory, time_edge
from execution.backend import BackendError, RobotBackend, TrajectoryCheck, validate_trajectory

if TYPE_CHECKING:
    from casco_robot.rerun_log import RerunLog
    from casco_robot.robot import Robot


class ExecutionError(CascoError):
    """Execution stopped early (backend fault, bad plan). ``report`` holds what was done up to then."""

    def __init__(self, message: str, report: ExecutionReport) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class Plan:
    """What the executor needs from a planner's result.

    ``vertices``: the roadmap path v_0..v_n. ``vertex_configs``: (N, 7) joint configurations of
    all roadmap vertices (indexed by vertex id). ``predicted``: the predicted arrangement after
    each edge (n entries). ``direct`` / ``cascade``: the predicted A_e / B_e bitmasks per edge.
    ``cost``: the planner's objective value (informational).
    """

    vertices: list[int]
    vertex_configs: np.ndarray
    predicted: list[Arrangement]
    direct: list[int]
    cascade: list[int]
    cost: float = math.nan

    def __post_init__(self) -> None:
        self.vertices = [int(v) for v in self.vertices]
        self.vertex_configs = np.asarray(self.vertex_configs, dtype=float)
        if not self.vertices:
            raise ConfigError("plan has no vertices")
        if self.vertex_configs.ndim != 2 or self.vertex_configs.shape[1] != 7:
            raise ConfigError(f"plan vertex_configs must have shape (N, 7), got {self.vertex_configs.shape}")
        n = len(self.vertices) - 1
        for name in ("predicted", "direct", "cascade"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"plan has {n} edges but {len(getattr(self, name))} entries in '{name}'")
        bad = [v for v in self.vertices if not 0 <= v < len(self.vertex_configs)]
        if bad:
            raise ConfigError(f"plan vertices {bad} are not roadmap vertices (0..{len(self.vertex_configs) - 1})")

    @property
    def num_edges(self) -> int:
        return len(self.vertices) - 1

    def edge(self, k: int) -> tuple[int, int]:
        return self.vertices[k], self.vertices[k + 1]


Replanner = Callable[[int, Arrangement, int], "Plan | None"]


class LostObjects(Protocol):
    """An observation that also tells which objects the observer lost (perception.tracking.Observation;
    ``vanished``, the lost ones with no observed pose, is read when present)."""

    @property
    def arrangement(self) -> Arrangement: ...

    @property
    def lost(self) -> int: ...


Observer = Callable[[Arrangement | None, float], "Arrangement | LostObjects | None"]


class _Recoverable(Protocol):
    """A backend that can clear a fault (``recover()``: libfranka's automatic error recovery)."""

    def recover(self) -> None: ...


@dataclass
class ExecutorOptions:
    """Settings of the executor.

    ``speed_factor``: the time law's speed factor (must equal the planner's, so what was
    predicted is what is executed). ``discrepancy_position`` (m) / ``discrepancy_rotation``
    (rad): the threshold delta on the largest object error against the prediction.
    ``displacement_position`` / ``displacement_rotation``: the displacement tolerance against the
    episode-start arrangement (the planner's). ``max_replans``: replans allowed per run.
    ``log_rate_hz``: rate of robot poses logged to Rerun. ``check``: the trajectory check.
    ``start_tolerance``: largest joint distance (rad) between the robot and the plan's first vertex.
    ``max_recoveries``: backend faults recovered per run (recover, back off, replan with the edge
    blocked); 0: a fault stops the run.
    ``resync_tolerance``: largest joint distance (rad) between the measured joints and the vertex an
    edge starts from (an arm a contact held off its last vertex); the edge then starts from the
    measured joints. Farther off, the run stops with a fault.
    """

    speed_factor: float = 0.5
    discrepancy_position: float = 0.02
    discrepancy_rotation: float = math.radians(15.0)
    displacement_position: float = 0.01
    displacement_rotation: float = math.radians(10.0)
    max_replans: int = 3
    log_rate_hz: float = 30.0
    check: TrajectoryCheck | None = None
    start_tolerance: float = 1e-2
    resync_tolerance: float = 0.1
    max_recoveries: int = 2

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field (also when filled from a config file)."""
        for name in (
            "speed_factor",
            "discrepancy_position",
            "discrepancy_rotation",
            "displacement_position",
            "displacement_rotation",
            "log_rate_hz",
            "start_tolerance",
            "resync_tolerance",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < math.inf:
                raise ConfigError(f"ExecutorOptions.{name} must be a finite number > 0, got {v!r}")
        if self.speed_factor > 1:
            raise ConfigError(f"ExecutorOptions.speed_factor must lie in (0, 1], got {self.speed_factor!r}")
        for name in ("max_replans", "max_recoveries"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ConfigError(f"ExecutorOptions.{name} must be an integer >= 0, got {v!r}")


@dataclass
class EdgeRecord:
    """One executed edge: what was commanded and how the observation compared with the prediction."""

    index: int  # position in the execution (0, 1, ... across replans)
    edge: tuple[int, int]
    start_time: float  # s on the execution clock (sum of executed trajectory durations)
    duration: float  # s, the timed trajectory's
    wall_time: float  # s spent in the backend's follow (real time on hardware)
    position_error: float  # max over objects of |observed - predicted| (m); nan without observation
    rotation_error: float  # rad
    worst_object: int  # index of the object with the largest position error (-1 without observation)
    predicted_displaced: int  # A_e | B_e of the plan
    start_offset: float = 0.0  # rad, measured joints vs the edge's start vertex (> 0: timed from the measured joints)
    lost: int = 0  # objects the observer reported lost after this edge (bitmask)
    fault: str | None = None  # the backend fault that stopped the edge (recovered: ExecutionReport.recoveries)


@dataclass
class RecoveryRecord:
    """One recovered backend fault: the edge it stopped, where the arm was, how it backed off."""

    after_edge: int  # EdgeRecord.index of the edge the fault stopped
    edge: tuple[int, int]
    fault: str
    stopped_at: np.ndarray  # measured joints after recover()
    back_off: float  # rad, largest joint distance moved back to the edge's start vertex (0: already there)
    back_off_duration: float  # s, the timed move back


@dataclass
class ReplanRecord:
    """One replan: why (which object, how far off) and what came of it."""

    after_edge: int  # EdgeRecord.index of the edge whose outcome triggered it
    vertex: int
    object_index: int
    object_name: str
    position_error: float
    rotation_error: float
    paid: int  # bitmask handed to the replanner
    new_plan_edges: int | None  # None: the replanner found no plan
    wall_time: float
    cause: str = "discrepancy"  # "discrepancy" (above delta), "lost" (the observer lost objects) or "blocked" (a recovered fault)
    absent: int = 0  # vanished objects the replan's scene leaves out (bitmask)
    blocked: tuple[tuple[int, int], ...] = ()  # directed edges blocked in the replan
    lost_names: tuple[str, ...] = ()  # cause "lost": the objects newly lost

    @property
    def reason(self) -> str:
        if self.cause == "blocked":
            return (
                f"the arm was stopped on edge {'; '.join(f'{u}->{v}' for u, v in self.blocked)}, blocked in the replan"
            )
        if self.cause == "lost":
            return f"the camera lost {', '.join(self.lost_names)}"
        return f"{self.object_name} is {self.position_error * 100:.1f} cm / {math.degrees(self.rotation_error):.1f} deg off the prediction"


@dataclass
class ExecutionReport:
    """The outcome of one run.

    ``status``: "reached_goal", "replan_limit" (delta exceeded before the goal with ``max_replans`` used),
    "no_plan" (the replanner found none), or "fault" (the backend stopped and was not recovered; see
    ``error``; ``recoveries`` lists the faults that were).
    ``displaced``: bitmask of objects observed out of the displacement tolerance of the episode
    start after any edge, or reported lost (``lost``: vanished or fell) by the observer;
    ``realized_risk``: the sum of their risks.
    """

    status: str
    edges: list[EdgeRecord] = field(default_factory=list)
    replans: list[ReplanRecord] = field(default_factory=list)
    recoveries: list[RecoveryRecord] = field(default_factory=list)
    displaced: int = 0  # only as complete as the observations (see ``observed_edges``)
    displaced_names: list[str] = field(default_factory=list)
    lost: int = 0
    realized_risk: float = 0.0
    predicted_paid: int = 0
    start_arrangement: Arrangement | None = None
    final_arrangement: Arrangement | None = None
    final_vertex: int = -1
    execution_time: float = 0.0
    observed_edges: int = 0  # edges after which the backend returned an observation
    error: str | None = None

    @property
    def reached_goal(self) -> bool:
        return self.status == "reached_goal"


@dataclass
class _Discrepancy:
    """Why an observation calls for a replan: the object farthest off the prediction relative to delta
    (``worst``; ``off_prediction``: beyond delta), and the objects the observer newly lost."""

    observed: Arrangement
    worst: int  # -1: no objects
    position: np.ndarray  # m per object, observed vs predicted
    rotation: np.ndarray  # rad per object
    off_prediction: bool
    newly_lost: int

    def at_goal(self, names: Sequence[str]) -> str:
        """What is off, for the event of a discrepancy at the goal."""
        if self.off_prediction:
            return f"{names[self.worst]} {self.position[self.worst] * 100:.1f} cm off the prediction"
        return f"lost {names_of(self.newly_lost, names)}"

    def at_limit(self, names: Sequence[str]) -> str:
        """What is off, for the error of a discrepancy with the replans used up."""
        if self.off_prediction:
            w = self.worst
            return f"{names[w]} {self.position[w] * 100:.1f} cm, {math.degrees(self.rotation[w]):.1f} deg off"
        return f"lost {names_of(self.newly_lost, names)}"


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
    ) -> None:
        self.backend = backend
        self.observer = observer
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

        Per edge: time and check it, follow it, and then either handle the fault that stopped it
        (recover, back off, replan with the edge blocked) or observe, compare with the prediction
        and decide whether to go on, to replan from the edge's end vertex, or to stop.
        """
        report = self._begin(plan, start_arrangement)
        clock = 0.0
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
        """The report of a new run: the episode-start arrangement (given, or observed now) and the
        check that the robot stands at the plan's first vertex."""
        o = self.options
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
        report = ExecutionReport(
            status="running", start_arrangement=x0, final_vertex=plan.vertices[0], final_arrangement=x0
        )
        q_now = self.backend.read_joints()
        off = np.abs(q_now - plan.vertex_configs[plan.vertices[0]]).max()
        if off > o.start_tolerance:
            raise ExecutionError(
                f"robot is {off:.4f} rad from the plan's first vertex {plan.vertices[0]} (tolerance {o.start_tolerance} rad)",
                report,
            )
        return report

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
        try:
            q_from = q_meas if resync else plan.vertex_configs[u]
            trajectory = time_edge(q_from, plan.vertex_configs[v], o.speed_factor)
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
            try:
                # the straight joint segment back to q_u, timed by the shared law (what was executed, reversed)
                trajectory = time_edge(q_stop, q_u, o.speed_factor)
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
        """End the run on a fault that is not recovered: stop the arm, log, finish the report, raise."""
        report.status, report.error = "fault", message
        self._safe_stop()
        self._event(clock, message, "ERROR")
        self._finish(report, clock)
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
