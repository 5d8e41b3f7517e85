"""The transition model Simulate(X, q_e) -> (X', A_e, B_e) | failure, as the search sees it.

The search is generic over this protocol: the MuJoCo rollout model implements it for real
scenes, a synthetic table-driven model implements it for tests. Object sets are bitmasks
(bit i = object i in scene order), so paid sets and unions are single integer operations.

Semantics (DESIGN.md, "Rollout of an edge"):
- displacement is measured from the episode-start arrangement the model was built with,
  not from the edge's start arrangement; an object belongs to an edge's sets when it is out
  of tolerance of its episode-start pose at some time during the edge *and* moved during
  this edge (an object displaced earlier counts again only when it moves out of tolerance of its
  pose at the edge's start: it is paid already, and its sub-tolerance jostling would only flip sets);
- ``direct`` (A_e) = displaced objects that touched a robot geom during the edge,
  ``cascade`` (B_e) = the other displaced objects; the two are disjoint;
- a failed transition has ``failure`` set to a short reason ("blocked", "never_disturb",
  "left_workspace", "fell_off_support", "unsettled", "target_displaced") and no successor;
  "blocked" = the arm stayed off its commanded path (not an impact transient) or, with a force
  limit set, pushed harder than the limit; "target_displaced" = the goal's target object was
  displaced (an object goal: its pre-grasp poses hold only where the target stands in X0);
- ``peak_force`` is the largest robot-object contact force of the rollout, recorded for every
  simulated edge (failed or not), so an evaluation can judge a plan at any force limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from casco_robot.scene import Arrangement

Edge = tuple[int, int]  # directed roadmap edge (u, v), vertex indices

FAILURE_REASONS = ("blocked", "never_disturb", "left_workspace", "fell_off_support", "unsettled", "target_displaced")


@dataclass(frozen=True)
class Transition:
    """Outcome of one edge from one arrangement."""

    arrangement: Arrangement | None  # X' (None on failure)
    direct: int = 0  # A_e bitmask
    cascade: int = 0  # B_e bitmask
    failure: str | None = None
    simulated: bool = True  # False when the contact-free shortcut answered without physics
    detail: str = ""  # human-readable context for a failure (which object, how far)
    peak_force: float = 0.0  # N, largest robot-object contact force during the rollout (0 without physics)

    @property
    def ok(self) -> bool:
        """True if the transition did not fail."""
        return self.failure is None

    @property
    def displaced(self) -> int:
        """Y_e = A_e | B_e."""
        return self.direct | self.cascade


@runtime_checkable
class TransitionModel(Protocol):
    """What the search calls. Implementations are deterministic: equal inputs give equal outputs."""

    @property
    def num_objects(self) -> int:
        """Number of objects m (bit i of every mask is object i)."""
        ...

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        """Roll out ``edge`` from ``arrangement`` (objects at rest, robot at the edge's first vertex)."""
        ...

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        """Several rollouts at once (on all cores where the model can); same results as one at a time."""
        ...

    def certain_direct(self, edge: Edge) -> int:
        """Bitmask of objects that *must* be displaced on ``edge`` if still within tolerance of their
        episode-start pose when it begins (no simulation needed; 0 when the model knows none).
        Soundness is the implementation's obligation: the certain-displacement heuristic relies on it."""
        ...


@runtime_checkable
class SpeculatingModel(TransitionModel, Protocol):
    """A transition model with rollout threads that may simulate what the caller will likely ask for next
    (the MuJoCo model): the search names its guesses, the answers it asks for stay its own."""

    @property
    def threads(self) -> int:
        """Threads the physics may run in, the calling thread included (speculation needs two)."""
        ...

    def speculate(self, queries: Sequence[tuple[Arrangement, Edge]], depth: int = 3) -> None:
        """Transitions the caller will likely ask for next, best first."""
        ...

    def end_speculation(self) -> None:
        """The caller needs none of the guesses any more."""
        ...

    def contact_free(self, arrangement: Arrangement, edge: Edge) -> bool:
        """True if ``edge`` from ``arrangement`` needs no physics (the answer is (X, 0, 0))."""
        ...
