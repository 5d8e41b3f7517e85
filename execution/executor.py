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

A contact can leave the arm held slightly off the vertex it was sent to; the next edge then
starts from the measured joints (a straight segment to its end vertex, timed by the same law)
as long as they are within ``resync_tolerance`` of the vertex, and the run stops otherwise.

The planner is reached only through two plain things: a :class:`Plan` and a ``replan``
callable ``(current_vertex, observed_arrangement, paid_mask) -> Plan | None``. Object sets are
bitmasks over the scene's objects (bit i = object i), as in :mod:`planning.transition`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from casco_robot.objectsets import mask_where, names_of, pay_once_risk
from casco_robot.scene import Arrangement
from casco_robot.timing import time_edge
from execution.backend import BackendError, RobotBackend, TrajectoryCheck, validate_trajectory


class ExecutionError(CascoError):
    """Execution stopped early (backend fault, bad plan). ``report`` holds what was done up to then."""

    def __init__(self, message: str, report: ExecutionReport):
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

    def __post_init__(self):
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

    def __post_init__(self):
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
        if isinstance(self.max_replans, bool) or not isinstance(self.max_replans, int) or self.max_replans < 0:
            raise ConfigError(f"ExecutorOptions.max_replans must be an integer >= 0, got {self.max_replans!r}")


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

    @property
    def reason(self) -> str:
        return f"{self.object_name} is {self.position_error * 100:.1f} cm / {math.degrees(self.rotation_error):.1f} deg off the prediction"


@dataclass
class ExecutionReport:
    """The outcome of one run.

    ``status``: "reached_goal", "replan_limit" (delta exceeded before the goal with ``max_replans`` used),
    "no_plan" (the replanner found none), or "fault" (the backend stopped; see ``error``).
    ``displaced``: bitmask of objects observed out of the displacement tolerance of the episode
    start after any edge, or reported lost (``lost``: vanished or fell) by the observer;
    ``realized_risk``: the sum of their risks.
    """

    status: str
    edges: list[EdgeRecord] = field(default_factory=list)
    replans: list[ReplanRecord] = field(default_factory=list)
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
        risks: Sequence[float],
        object_names: Sequence[str] | None = None,
        options: ExecutorOptions | None = None,
        rerun=None,
        robot=None,
        base_T: np.ndarray | None = None,
        observer: Callable | None = None,
    ):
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

    def risk_of(self, mask: int) -> float:
        return pay_once_risk(mask, self.risks)

    def run(self, plan: Plan, replan: Replanner, start_arrangement: Arrangement | None = None) -> ExecutionReport:
        """Execute ``plan``; replan with ``replan`` on discrepancies. Raises ExecutionError on a fault (``.report`` attached).

        ``start_arrangement``: the episode-start arrangement displacement is measured from
        (default: observed now, before moving).
        """
        o = self.options
        b = self.backend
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
        q_now = b.read_joints()
        off = np.abs(q_now - plan.vertex_configs[plan.vertices[0]]).max()
        if off > o.start_tolerance:
            raise ExecutionError(
                f"robot is {off:.4f} rad from the plan's first vertex {plan.vertices[0]} (tolerance {o.start_tolerance} rad)",
                report,
            )
        clock = 0.0
        k = 0
        while k < plan.num_edges:
            u, v = plan.edge(k)
            q_meas = b.read_joints()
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
            wall0 = time.perf_counter()
            try:
                b.follow(trajectory)
            except (BackendError, CascoError) as e:
                report.status, report.error = (
                    "fault",
                    f"backend failed on edge {u}->{v} (execution edge {len(report.edges)}): {e}",
                )
                self._safe_stop()
                self._event(clock, report.error, "ERROR")
                self._finish(report, clock)
                raise ExecutionError(report.error, report) from e
            wall = time.perf_counter() - wall0
            self._log_motion(trajectory, clock)
            clock += trajectory.duration
            report.final_vertex = v
            report.predicted_paid |= plan.direct[k] | plan.cascade[k]
            observed, lost = self._observe(plan.predicted[k], clock)
            rec = EdgeRecord(
                len(report.edges),
                (u, v),
                clock - trajectory.duration,
                trajectory.duration,
                wall,
                math.nan,
                math.nan,
                -1,
                plan.direct[k] | plan.cascade[k],
                start_offset=start_off if resync else 0.0,
                lost=lost,
            )
            report.edges.append(rec)
            if observed is None:  # blind backend: follow the plan open loop
                self._event(clock, f"edge {u}->{v}: no observation, continuing open loop", "WARN")
                k += 1
                continue
            report.final_arrangement = observed
            report.observed_edges += 1
            if x0 is not None:
                report.displaced |= mask_where(
                    observed.displaced_mask(x0, o.displacement_position, o.displacement_rotation)
                )
            if lost & ~report.lost:
                self._event(
                    clock,
                    f"after edge {u}->{v}: lost {names_of(lost & ~report.lost, self.object_names)} (counted displaced)",
                    "WARN",
                )
            report.lost |= lost
            report.displaced |= lost  # a vanished or fallen object left its tolerance: paid
            predicted = plan.predicted[k]
            if len(observed) != len(predicted):
                report.status, report.error = (
                    "fault",
                    f"observation after edge {u}->{v} has {len(observed)} objects, the plan predicts {len(predicted)}",
                )
                self._finish(report, clock)
                raise ExecutionError(report.error, report)
            dp, dr = observed.deviation(predicted)
            worst = (
                int(np.argmax(np.maximum(dp / o.discrepancy_position, dr / o.discrepancy_rotation))) if len(dp) else -1
            )
            rec.position_error = float(dp.max(initial=0.0))
            rec.rotation_error = float(dr.max(initial=0.0))
            rec.worst_object = worst
            if self.rerun is not None:
                self.rerun.log_predicted_vs_observed(clock, predicted, observed)
                self.rerun.log_arrangement(observed)
            if worst < 0 or (dp[worst] <= o.discrepancy_position and dr[worst] <= o.discrepancy_rotation):
                k += 1
                continue
            if k == plan.num_edges - 1:  # at the goal nothing is left to replan; the edge record keeps the error
                self._event(
                    clock,
                    f"discrepancy at the goal: {self.object_names[worst]} {dp[worst] * 100:.1f} cm off the prediction",
                    "WARN",
                )
                k += 1
                continue
            # Discrepancy above delta: replan from here, with what is already displaced as paid.
            if len(report.replans) >= o.max_replans:
                report.status = "replan_limit"
                report.error = f"discrepancy after edge {u}->{v} ({self.object_names[worst]} {dp[worst] * 100:.1f} cm, {math.degrees(dr[worst]):.1f} deg off) but the {o.max_replans} allowed replans are used up"
                self._event(clock, report.error, "ERROR")
                self._finish(report, clock)
                return report
            paid = report.displaced | report.predicted_paid
            wall0 = time.perf_counter()
            new_plan = replan(v, observed, paid)
            rp = ReplanRecord(
                rec.index,
                v,
                worst,
                self.object_names[worst],
                float(dp[worst]),
                float(dr[worst]),
                paid,
                None if new_plan is None else new_plan.num_edges,
                time.perf_counter() - wall0,
            )
            report.replans.append(rp)
            self._event(
                clock, f"replanning at vertex {v}: {rp.reason}; paid {names_of(paid, self.object_names)}", "WARN"
            )
            if new_plan is None:
                report.status, report.error = "no_plan", f"replanner found no plan from vertex {v} after: {rp.reason}"
                self._finish(report, clock)
                return report
            if new_plan.vertices[0] != v:
                report.status, report.error = (
                    "fault",
                    f"replanner returned a plan starting at vertex {new_plan.vertices[0]}, not at the current vertex {v}",
                )
                self._finish(report, clock)
                raise ExecutionError(report.error, report)
            plan, k = new_plan, 0
        report.status = "reached_goal"
        self._finish(report, clock)
        return report

    # ------------------------------------------------------------------ helpers

    def _observe(self, predicted: Arrangement | None, clock: float) -> tuple[Arrangement | None, int]:
        """The observed arrangement (None: blind backend) and the bitmask of objects the observer lost."""
        out = self.observer(predicted, clock) if self.observer is not None else self.backend.observe_arrangement()
        if out is None or isinstance(out, Arrangement):
            return out, 0
        return out.arrangement, int(out.lost)

    def _finish(self, report: ExecutionReport, clock: float) -> None:
        report.execution_time = clock
        report.displaced_names = names_of(report.displaced, self.object_names)
        report.realized_risk = self.risk_of(report.displaced)
        self._event(
            clock,
            f"execution {report.status}: {len(report.edges)} edges, {len(report.replans)} replans, displaced {report.displaced_names}, realized risk {report.realized_risk:g}",
        )

    def _safe_stop(self) -> None:
        try:
            self.backend.stop()
        except CascoError:
            pass  # the fault being reported is the one that matters

    def _event(self, clock: float, text: str, level: str = "INFO") -> None:
        if self.rerun is not None:
            self.rerun.log_event(clock, text, level)

    def _log_motion(self, trajectory, clock: float) -> None:
        if self.rerun is None or self.robot is None:
            return
        t = trajectory.times(self.options.log_rate_hz)
        q = trajectory.sample(t)[0]
        for tk, qk in zip(t, q):
            self.rerun.at_time(clock + float(tk))
            self.rerun.log_robot(self.robot, qk, self.base_T)
