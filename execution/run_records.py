"""What a run of the executor records: the plan it follows and the report of what it did.

``Plan`` is what the executor needs from a planner's result; ``ExecutionReport`` holds the executed
edges (``EdgeRecord``), replans (``ReplanRecord``) and recovered faults (``RecoveryRecord``);
``ExecutionError`` carries the report of a run that stopped early; ``Replanner`` and ``Observer``
are the executor's two callbacks; ``_Discrepancy`` is the executor's own record of why an
observation calls for a replan. The executor itself is
:mod:`execution.executor`, which exports these names too.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from casco_robot.objectsets import names_of
from casco_robot.scene import Arrangement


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
    "no_plan" (the replanner found none), "fault" (the backend stopped and was not recovered, or a motion
    was refused; see ``error``; ``recoveries`` lists the faults that were), "user_stop" (the operator pressed
    the user stop: never recovered automatically), or "declined" (the plan was shown and not confirmed:
    nothing moved).
    ``start_move`` (rad) / ``start_move_duration`` (s): the move to the plan's start (0: none needed).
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
    start_move: float = 0.0
    start_move_duration: float = 0.0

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
