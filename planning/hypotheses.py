"""Risk-bounded CaSCo: one transition model over an ensemble of physics hypotheses (issue #33).

The nominal transition model predicts one world; the world the plan meets differs from it (masses,
frictions, rolling resistance, poses: ``casco_robot.model_error``). Here the planner holds M
hypotheses, member 0 the nominal scene and members 1..M-1 drawn from the same documented error
distribution as the reality-gap benchmark's true worlds (seeded on a stream of their own, so no
hypothesis is a benchmark world), and plans against all of them at once:

- **State**: (v, the members' arrangements, Z). Each member carries its own arrangement forward;
  :class:`JointArrangement` holds them, its key the concatenated member keys, its poses member 0's
  (the nominal prediction the executor compares observations with). The search sees an ordinary
  :class:`~planning.transition.TransitionModel` whose arrangements are joint, so ``casco_search``
  runs unchanged and stays exact over the joint state space.
- **Edge charge**: A = the union of the members' direct sets, B = the union of their cascade sets
  minus A; the pay-once cost is then the risk of everything any member displaces.
- **Failure rule** (``HypothesisOptions.failure_rule``): "any" (default): the edge fails when any
  member fails; a plan's displaced set then bounds every member's, and every member completes it.
  "share": the edge fails when more than ``failure_share`` of the M members have failed on it or
  before (a failed member is dropped from the state); the plan then completes in at least
  (1 - share) M members and its displaced set bounds only the surviving members'.
- **Bounds**: ``certain_direct`` is the union of the members' labels under "any" (an unpaid object is
  within tolerance in every member, so a member that has it in its label displaces it or fails, and
  then the edge fails), the intersection under "share" (every surviving member displaces it).
  ``contact_free`` holds when it holds for every live member (the answer is then the joint X itself).
  A failure only removes successors, so every heuristic stays admissible and consistent.
- **Work**: the members run side by side on ``RolloutOptions.workers`` threads (one MuJoCo model and
  data per member; MuJoCo releases the GIL while it steps), each with its own contact-free shortcut
  and free prefix. Identical contact-free prefixes are not shared between members (each member's
  physics starts at its own first approach). The members' own speculation is off (they run with one
  thread each) and the ensemble does not speculate.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import numpy as np

from casco_robot.errors import CascoError, ConfigError
from casco_robot.model_error import (
    REST_TOLERANCE_M,
    ErrorDraw,
    ModelError,
    draw_error,
    perturbed_scene,
    rest_motion,
    scale_resistance,
)
from casco_robot.scene import Arrangement, Scene
from planning.ensemble import nudge_arrangement
from planning.rollout_options import RolloutOptions, RolloutStats
from planning.transition import Edge, Transition, TransitionModel

FAILURE_RULES = ("any", "share")
HYPOTHESIS_STREAM = 0x6879706F  # the hypotheses' seed stream ("hypo"): never a benchmark world's (instance, world)
T = TypeVar("T")


@dataclass
class HypothesisOptions:
    """The physics hypotheses a plan must hold in (module docstring).

    Fields:
        members: M, the number of hypotheses, the nominal scene included; 1 = nominal CaSCo (off).
        error: the distribution members 1..M-1 are drawn from (the reality gap's by default).
        failure_rule: "any" (an edge fails when any member fails) or "share" (when more than
            ``failure_share`` of the members have failed).
        failure_share: the share of members that may fail with "share" (0 <= share < 1).
        seed: member k is drawn from ``default_rng((HYPOTHESIS_STREAM, seed, k))``, redrawn until it rests.
    """

    members: int = 1
    error: ModelError = field(default_factory=ModelError)
    failure_rule: str = "any"
    failure_share: float = 0.25
    seed: int = 0

    def validate(self) -> None:
        """ConfigError naming the field that is out of range."""
        if self.members < 1:
            raise ConfigError(f"members must be an integer >= 1, got {self.members!r}")
        if self.failure_rule not in FAILURE_RULES:
            raise ConfigError(f"failure_rule must be one of {FAILURE_RULES}, got {self.failure_rule!r}")
        if not 0.0 <= self.failure_share < 1.0:
            raise ConfigError(f"failure_share must lie in [0, 1), got {self.failure_share!r}")
        if self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        self.error.validate()

    @property
    def enabled(self) -> bool:
        return self.members > 1

    @property
    def tolerated(self) -> float:
        """How many failed members an edge tolerates: 0 with "any", share * M with "share"."""
        return 0.0 if self.failure_rule == "any" else self.failure_share * self.members


class JointArrangement(Arrangement):
    """The members' arrangements (None: a member that failed under the "share" rule). Its poses are the
    first live member's (member 0's while it lives), its key the tagged concatenation of the members'
    keys, so two joint arrangements are equal exactly when every member's is."""

    __slots__ = ("members",)

    def __init__(self, members: Sequence[Arrangement | None]) -> None:
        live = next((x for x in members if x is not None), None)
        if live is None:
            raise CascoError("a joint arrangement needs a live member")
        super().__init__(live.positions, live.quaternions)
        self.members: tuple[Arrangement | None, ...] = tuple(members)
        self.key = b"".join(b"\x01" + x.key if x is not None else b"\x00" for x in self.members)
        self._hash = hash(self.key)

    def __repr__(self) -> str:
        return f"JointArrangement(M={len(self.members)}, m={len(self)}, key={self._hash & 0xFFFFFFFF:08x})"


class EnsembleModel:
    """A TransitionModel over the member models ``members`` (module docstring). ``lift(x)`` gives the
    members' arrangements of a plain arrangement ``x`` (a start or an observation; default: ``x`` for
    every member); ``workers`` threads run the members side by side (the caller's included)."""

    def __init__(
        self,
        members: Sequence[TransitionModel],
        options: HypothesisOptions,
        lift: Callable[[Arrangement], list[Arrangement]] | None = None,
        workers: int = 1,
    ) -> None:
        if not members:
            raise CascoError("an ensemble needs at least one member")
        n = {int(m.num_objects) for m in members}
        if len(n) != 1:
            raise CascoError(f"the members hold different numbers of objects: {sorted(n)}")
        self.members = list(members)
        self.hyp = replace(options, members=len(self.members))
        self.hyp.validate()
        self._lift = lift or (lambda x: [x] * len(self.members))
        self.workers = max(1, int(workers))
        self._pool = ThreadPoolExecutor(self.workers - 1) if self.workers > 1 and len(self.members) > 1 else None
        self.hypotheses: list[Hypothesis] = []  # what the MuJoCo members were drawn as (hypothesis_model)

    # ------------------------------------------------------------------ protocol

    @property
    def num_objects(self) -> int:
        """Number of objects (every member's)."""
        return int(self.members[0].num_objects)

    @property
    def threads(self) -> int:
        """1: the ensemble does not speculate (its members fill the threads instead)."""
        return 1

    def joint(self, x: Arrangement) -> JointArrangement:
        """``x`` as a joint arrangement: itself if it is one, else the members' arrangements of it."""
        if isinstance(x, JointArrangement):
            if len(x.members) != len(self.members):
                raise CascoError(
                    f"a joint arrangement of {len(x.members)} members, the ensemble has {len(self.members)}"
                )
            return x
        return JointArrangement(self._lift(x))

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        """Every live member's transition from its arrangement, combined (module docstring)."""
        j = self.joint(arrangement)
        jobs = [
            (lambda k=k, x=x: self.members[k].simulate(x, edge)) if x is not None else (lambda: None)
            for k, x in enumerate(j.members)
        ]
        return self._combine(j, self._run(jobs))

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        """Several queries: each member answers its part as one batch, the members side by side."""
        joints = [self.joint(x) for x, _ in queries]

        def member_batch(k: int) -> list[Transition | None]:
            idx = [i for i, j in enumerate(joints) if j.members[k] is not None]
            answers = self.members[k].simulate_batch([(joints[i].members[k], queries[i][1]) for i in idx])  # type: ignore[misc]
            out: list[Transition | None] = [None] * len(queries)
            for i, tr in zip(idx, answers):
                out[i] = tr
            return out

        per_member = self._run([lambda k=k: member_batch(k) for k in range(len(self.members))])
        return [self._combine(j, [per_member[k][i] for k in range(len(self.members))]) for i, j in enumerate(joints)]

    def shortcut_answer(self, arrangement: Arrangement, edge: Edge) -> Transition | None:
        """(X, 0, 0) without physics when every live member's shortcut answers, else None."""
        j = self.joint(arrangement)
        for k, x in enumerate(j.members):
            if x is None:
                continue
            answer = getattr(self.members[k], "shortcut_answer", None)
            if answer is None or answer(x, edge) is None:
                return None
        return Transition(j, 0, 0, None, simulated=False)

    def contact_free(self, arrangement: Arrangement, edge: Edge) -> bool:
        """True when the edge needs no physics in any live member."""
        j = self.joint(arrangement)
        for k, x in enumerate(j.members):
            free = getattr(self.members[k], "contact_free", None)
            if x is not None and (free is None or not free(x, edge)):
                return False
        return True

    def certain_direct(self, edge: Edge) -> int:
        """The union of the members' labels under "any", their intersection under "share" (module docstring)."""
        labels = [int(m.certain_direct(edge)) for m in self.members]
        out = labels[0]
        for lab in labels[1:]:
            out = out | lab if self.hyp.failure_rule == "any" else out & lab
        return out

    def speculate(self, queries: Sequence[tuple[Arrangement, Edge]], depth: int = 3) -> None:
        """No speculation (``threads`` is 1)."""

    def end_speculation(self) -> None:
        """No speculation."""

    # ------------------------------------------------------------------ what callers of the MuJoCo model read

    @property
    def stats(self) -> RolloutStats:
        """The members' counters, summed (a snapshot)."""
        total = RolloutStats()
        for m in self.members:
            st = getattr(m, "stats", None)
            if isinstance(st, RolloutStats):
                total.add(st)
        return total

    def objects_touched(self, arrangement: Arrangement, edge: Edge, margin: float = 0.0) -> int:
        """The nominal member's geometric labels (the static baselines' view)."""
        return int(self.members[0].objects_touched(self.joint(arrangement).members[0] or arrangement, edge, margin))  # type: ignore[attr-defined]

    def close(self) -> None:
        """Stop the threads and every member's."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for m in self.members:
            close = getattr(m, "close", None)
            if close is not None:
                close()

    def __enter__(self) -> EnsembleModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getattr__(self, name: str) -> Any:  # scene, start_arrangement, options, vertex_configs, ...: the nominal's
        if name == "members":
            raise AttributeError(name)
        return getattr(self.members[0], name)

    # ------------------------------------------------------------------ helpers

    def _run(self, jobs: Sequence[Callable[[], T]]) -> list[T]:
        """``jobs`` side by side: the caller and the pool's threads take the next waiting job in turn."""
        if self._pool is None or len(jobs) < 2:
            return [job() for job in jobs]
        out: list[Any] = [None] * len(jobs)
        order = iter(range(len(jobs)))
        lock = threading.Lock()

        def loop() -> None:
            while True:
                with lock:
                    i = next(order, None)
                if i is None:
                    return
                out[i] = jobs[i]()

        futures = [self._pool.submit(loop) for _ in range(min(self.workers - 1, len(jobs) - 1))]
        loop()
        for f in futures:
            f.result()
        return out

    def _combine(self, j: JointArrangement, trs: Sequence[Transition | None]) -> Transition:
        """The ensemble's transition from the members' (None: a member dead before this edge)."""
        done = [tr for tr in trs if tr is not None]
        peak = max((tr.peak_force for tr in done), default=0.0)
        simulated = any(tr.simulated for tr in done)
        failed = [k for k, tr in enumerate(trs) if tr is not None and not tr.ok]
        dead = sum(tr is None for tr in trs)
        if failed and (len(failed) + dead > self.hyp.tolerated or len(failed) == len(done)):
            k = failed[0]
            tr = trs[k]
            assert tr is not None
            detail = f"{len(failed)} of {len(trs)} hypotheses failed; hypothesis {k}: {tr.detail}"
            return Transition(None, 0, 0, tr.failure, simulated, detail, peak)
        direct = cascade = 0
        new: list[Arrangement | None] = []
        for tr in trs:
            if tr is None or not tr.ok:
                new.append(None)
                continue
            direct |= tr.direct
            cascade |= tr.cascade
            new.append(tr.arrangement)
        if not simulated and all(a is b for a, b in zip(new, j.members)):
            return Transition(j, 0, 0, None, False, "", peak)
        return Transition(JointArrangement(new), direct, cascade & ~direct, None, simulated, "", peak)


# ----------------------------------------------------------------------------- MuJoCo hypotheses


@dataclass
class Hypothesis:
    """Member k's world: its scene (masses, frictions and poses drawn), the draw, and the redraws it took."""

    index: int
    scene: Scene
    draw: ErrorDraw | None  # None: the nominal scene
    redraws: int = 0


def draw_hypotheses(scene: Scene, options: HypothesisOptions, physics: Any = None) -> list[Hypothesis]:
    """Member 0 = ``scene``; member k >= 1 = ``scene`` under a draw of ``options.error`` from
    ``default_rng((HYPOTHESIS_STREAM, seed, k))``, redrawn until it rests (``casco_robot.model_error``)."""
    from casco_robot.world import World

    out = [Hypothesis(0, scene, None)]
    n = len(scene.objects)
    for k in range(1, options.members):
        rng = np.random.default_rng((HYPOTHESIS_STREAM, int(options.seed), k))
        motion = math.inf
        for attempt in range(options.error.max_redraws + 1):
            draw = draw_error(rng, options.error, n)
            sk = perturbed_scene(scene, draw)
            world = World(sk, physics)
            scale_resistance(world.model, world.geom_object, draw.friction, draw.rolling)
            motion = rest_motion(world, world.make_data())
            if motion <= REST_TOLERANCE_M:
                out.append(Hypothesis(k, sk, draw, attempt))
                break
        else:
            raise CascoError(
                f"{scene.name}: no hypothesis {k} rests within {options.error.max_redraws + 1} draws "
                f"(last moved {motion * 1e3:.1f} mm)"
            )
    return out


def hypothesis_model(
    scene: Scene,
    vertex_configs: np.ndarray,
    rollout: RolloutOptions,
    options: HypothesisOptions,
    start_arrangement: Arrangement | None = None,
) -> EnsembleModel:
    """The ensemble of MuJoCo transition models of the hypotheses of ``scene`` (``draw_hypotheses``), each
    with one thread, run side by side on ``rollout.workers`` threads. Member k's X0 is its own scene's
    arrangement; a plain arrangement (a replan's observation) is lifted to member k by member k's nudge."""
    from planning.rollout import MujocoTransitionModel

    hyps = draw_hypotheses(scene, options, rollout.physics)
    single = replace(rollout, workers=1)
    x0 = start_arrangement if start_arrangement is not None else scene.arrangement()
    models = []
    starts = []
    for h in hyps:
        xk = x0 if h.draw is None else h.scene.arrangement()
        tm = MujocoTransitionModel(h.scene, vertex_configs, single, start_arrangement=xk)
        if h.draw is not None:
            scale_resistance(tm.model, tm.world.geom_object, h.draw.friction, h.draw.rolling)
        models.append(tm)
        starts.append(xk)

    def lift(x: Arrangement) -> list[Arrangement]:
        if x.key == x0.key:
            return list(starts)
        return [x if h.draw is None else nudge_arrangement(x, h.draw.shift, h.draw.yaw) for h in hyps]

    model = EnsembleModel(models, options, lift, workers=rollout.workers)
    model.hypotheses = hyps
    return model
