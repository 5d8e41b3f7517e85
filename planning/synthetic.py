"""A seeded, table-driven synthetic world implementing TransitionModel, and brute-force reference solvers.

Each object i has a discrete state 0..K-1 (0 = its episode-start pose), encoded in the
Arrangement as x = 0.1 * state (y = 0.5 * i, z = 0, identity orientation). Any change of
state is a displacement (the object left its start pose during the edge or started away from
it). Per directed edge the tables say

- *contacts*: objects the robot sweeps through, each with a push table state -> new state
  (None: not reached in that state, K: pushed out of the workspace) and an optional condition
  "only while object j is in state q" (j shields or exposes i), so direct sets depend on the
  arrangement;
- *blocks*: "fails ('blocked') while object j is in state q";

and per (object, arrival state) *cascade* rules push a third object when it is in given
states, transitively, each object moving at most once per edge. A moved never-disturb object
fails the transition, and so does a moved goal target (``target``, a mask: "target_displaced"). Edges that reach nothing are answered as the contact-free shortcut
(``simulated=False``).

``certain_direct(e)`` lists the objects with an unconditional contact rule that pushes them in
state 0: whenever such an object is still at its start pose, the edge displaces it (or fails).

With ``static=True`` outcomes ignore the arrangement (fixed direct and cascade sets, fixed
failures): a walk then costs the risk of the union of its edges' sets, and erasing its loops
gives a simple path that costs no more, so the simple-path optimum equals the optimum over the
augmented state space. In the dynamic world a walk may be cheaper (push a blocker away, come
back), which is why :func:`exhaustive_search` is the reference and simple paths are a check.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.objectsets import RiskTable
from casco_robot.scene import Arrangement
from planning.graph import RoadmapGraph
from planning.heuristics import INF
from planning.transition import Edge, Transition, TransitionModel

STATE_SPACING = 0.1  # x offset per discrete state, far above the arrangement key's quantum


@dataclass(frozen=True)
class ContactRule:
    obj: int
    push: tuple[int | None, ...]  # per current state: new state, None (no contact) or K (leaves workspace)
    condition: tuple[int, int] | None = None  # (j, q): contact only while object j is in state q


@dataclass(frozen=True)
class CascadeRule:
    target: int  # object pushed
    from_states: frozenset[int]  # pushed only if currently in one of these
    to_state: int


class SyntheticModel:
    """Deterministic table-driven TransitionModel (see module docstring)."""

    def __init__(
        self,
        num_objects: int,
        num_states: int,
        contacts: dict[Edge, list[ContactRule]],
        cascades: dict[tuple[int, int], list[CascadeRule]],
        blocks: dict[Edge, list[tuple[int, int]]],
        never_disturb: int = 0,
        memoize: bool = True,
        target: int = 0,
    ) -> None:
        self._m = int(num_objects)
        self.target = int(target)  # the goal's target object (mask): moving it fails the transition
        self.memoize = bool(memoize)
        self.num_states = int(num_states)
        self.contacts = contacts
        self.cascades = cascades
        self.blocks = blocks
        self.never_disturb = int(never_disturb)
        self.calls = 0
        # Outcomes are pure functions of (states, edge); memoized so brute force and several
        # searches on one instance stay cheap. ``calls`` still counts every request.
        self._memo: dict[tuple[bytes, Edge], Transition] = {}
        self._encoded: dict[tuple[int, ...], Arrangement] = {}
        self._decoded: dict[bytes, tuple[int, ...]] = {}

    @property
    def num_objects(self) -> int:
        """Number of objects m."""
        return self._m

    def encode(self, states: Sequence[int]) -> Arrangement:
        """The arrangement that stands for the per-object discrete states ``states``."""
        states = tuple(int(s) for s in states)
        arr = self._encoded.get(states)
        if arr is None:
            pos = [(STATE_SPACING * s, 0.5 * i, 0.0) for i, s in enumerate(states)]
            arr = Arrangement(pos, [(1.0, 0.0, 0.0, 0.0)] * self._m)
            if self.memoize:
                self._encoded[states] = arr
        return arr

    def decode(self, arrangement: Arrangement) -> list[int]:
        """The per-object discrete states an arrangement stands for (inverse of :meth:`encode`)."""
        states = self._decoded.get(arrangement.key)
        if states is None:
            states = tuple(int(round(x / STATE_SPACING)) for x in arrangement.positions[:, 0].tolist())
            if self.memoize:
                self._decoded[arrangement.key] = states
        return list(states)

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        """Apply the contact and cascade rules of ``edge`` to ``arrangement`` (memoized)."""
        self.calls += 1
        key = (arrangement.key, (int(edge[0]), int(edge[1])))
        tr = self._memo.get(key) if self.memoize else None
        if tr is None:
            tr = self._rollout(arrangement, key[1])
            if self.memoize:
                self._memo[key] = tr
        return tr

    def _rollout(self, arrangement: Arrangement, edge: Edge) -> Transition:
        states = self.decode(arrangement)
        for j, q in self.blocks.get(edge, ()):
            if states[j] == q:
                return Transition(None, failure="blocked", detail=f"object {j} in state {q} blocks edge {edge}")
        new = list(states)
        direct = 0
        moved = 0
        queue: deque[int] = deque()
        for rule in self.contacts.get(edge, ()):
            if rule.condition is not None and states[rule.condition[0]] != rule.condition[1]:
                continue
            t = rule.push[states[rule.obj]]
            if t is None:
                continue
            if t >= self.num_states:
                return Transition(None, failure="left_workspace", detail=f"object {rule.obj} pushed off")
            new[rule.obj] = t
            direct |= 1 << rule.obj
            moved |= 1 << rule.obj
            queue.append(rule.obj)
        if not direct:
            return Transition(arrangement, simulated=False)  # contact-free shortcut
        while queue:
            i = queue.popleft()
            for c in self.cascades.get((i, new[i]), ()):
                if moved >> c.target & 1 or new[c.target] not in c.from_states or new[c.target] == c.to_state:
                    continue
                new[c.target] = c.to_state
                moved |= 1 << c.target
                queue.append(c.target)
        return self._verdict(new, direct, moved)

    def _verdict(self, new: list[int], direct: int, moved: int) -> Transition:
        """The transition that moved ``moved`` (``direct`` by the robot) to the states ``new``."""
        if moved & self.never_disturb:
            return Transition(None, failure="never_disturb", detail="a never-disturb object moved")
        if moved & self.target:
            return Transition(None, failure="target_displaced", detail="the target moved")
        return Transition(self.encode(new), direct=direct, cascade=moved & ~direct)

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        """One :meth:`simulate` per query, in order."""
        return [self.simulate(a, e) for a, e in queries]

    def certain_direct(self, edge: Edge) -> int:
        """Objects an unconditional contact rule of ``edge`` always pushes (sound certain labels)."""
        mask = 0
        for rule in self.contacts.get(edge, ()):
            if rule.condition is None and rule.push[0] is not None:
                mask |= 1 << rule.obj
        return mask


class DelayedModel:
    """Wraps a TransitionModel so every transition costs time: real sleep, or advancing a fake clock."""

    def __init__(self, inner: TransitionModel, seconds: float, advance: Callable[[float], None] | None = None) -> None:
        self.inner, self.seconds, self.advance = inner, float(seconds), advance

    @property
    def num_objects(self) -> int:
        """Number of objects of the wrapped model."""
        return self.inner.num_objects

    def _wait(self, n: int) -> None:
        if self.advance is not None:
            self.advance(self.seconds * n)
        else:
            time.sleep(self.seconds * n)

    def simulate(self, arrangement: Arrangement, edge: Edge) -> Transition:
        """The wrapped model's answer, after advancing the fake clock by one delay."""
        self._wait(1)
        return self.inner.simulate(arrangement, edge)

    def simulate_batch(self, queries: Sequence[tuple[Arrangement, Edge]]) -> list[Transition]:
        """The wrapped model's answers, after one delay per query."""
        self._wait(len(queries))
        return self.inner.simulate_batch(queries)

    def certain_direct(self, edge: Edge) -> int:
        """The wrapped model's certain labels."""
        return self.inner.certain_direct(edge)


@dataclass
class SyntheticInstance:
    """One seeded planning problem: pass its fields to casco_search."""

    seed: int
    graph: RoadmapGraph
    model: SyntheticModel
    risks: np.ndarray
    start: int
    goal: int
    x0: Arrangement
    static: bool = False
    points: np.ndarray | None = field(default=None, repr=False)

    def problem(self) -> dict:
        """The keyword arguments of ``casco_search`` for this instance."""
        return dict(graph=self.graph, model=self.model, risks=self.risks, start=self.start, goal=self.goal, x0=self.x0)


def _random_graph(rng: np.random.Generator, n: int) -> tuple[list[list[int]], np.ndarray]:
    pts = rng.random((n, 2))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    adj: list[set[int]] = [set() for _ in range(n)]
    k = int(rng.integers(2, 4))
    for u in range(n):
        for w in np.argsort(d[u])[1 : k + 1]:
            adj[u].add(int(w))
            adj[int(w)].add(u)
    # Join components through their closest vertex pair so every instance is connected.
    while True:
        comp = [-1] * n
        c = 0
        for s in range(n):
            if comp[s] < 0:
                stack = [s]
                comp[s] = c
                while stack:
                    u = stack.pop()
                    for w in adj[u]:
                        if comp[w] < 0:
                            comp[w] = c
                            stack.append(w)
                c += 1
        if c == 1:
            break
        a = [u for u in range(n) if comp[u] == 0]
        b = [u for u in range(n) if comp[u] != 0]
        sub = d[np.ix_(a, b)]
        i, j = np.unravel_index(np.argmin(sub), sub.shape)
        adj[a[i]].add(b[j])
        adj[b[j]].add(a[i])
    return [sorted(s) for s in adj], pts


def _farthest_in_hops(adj: list[list[int]], start: int) -> int:
    """The vertex farthest in hops from ``start`` (ties: the largest index)."""
    hops = {start: 0}
    frontier = [start]
    while frontier:
        nxt = []
        for u in frontier:
            for w in adj[u]:
                if w not in hops:
                    hops[w] = hops[u] + 1
                    nxt.append(w)
        frontier = nxt
    return max(hops, key=lambda v: (hops[v], v))


def make_instance(
    seed: int,
    *,
    static: bool = False,
    vertices: tuple[int, int] = (8, 14),
    objects: tuple[int, int] = (3, 6),
    num_states: int = 3,
    memoize: bool = True,
) -> SyntheticInstance:
    """A seeded random synthetic planning problem (same seed, same instance).

    ``memoize`` keeps every outcome in the model (fast brute force and repeated searches in
    tests); benchmarks turn it off so every variant pays for its own rollouts."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(vertices[0], vertices[1] + 1))
    m = int(rng.integers(objects[0], objects[1] + 1))
    K = int(num_states)
    adj, pts = _random_graph(rng, n)
    start = int(np.argmin(pts[:, 0]))
    goal = _farthest_in_hops(adj, start)  # so routes have several edges
    # Risk values with deliberate ties, zeros and non-dyadic decimals (exact tie handling).
    risks = rng.choice([0.0, 0.1, 0.2, 0.3, 1.0, 1.0, 2.0, 3.0, 5.0, 8.0], size=m)
    never_disturb = (1 << int(rng.integers(m))) if rng.random() < 0.2 else 0
    contacts: dict[Edge, list[ContactRule]] = {}
    blocks: dict[Edge, list[tuple[int, int]]] = {}
    cascades: dict[tuple[int, int], list[CascadeRule]] = {}
    for u in range(n):
        for w in adj[u]:
            e = (u, w)
            touched = rng.choice(m, size=int(rng.choice([0, 0, 1, 1, 1, 2])), replace=False)
            rules = []
            for i in touched:
                i = int(i)
                if static:
                    push = tuple(s + 1 if s + 1 < K else K - 2 for s in range(K))
                    rules.append(ContactRule(i, push))
                    continue
                # Mostly pushed further from the start (objects rarely come back), sometimes
                # out of this sweep's reach, rarely off the workspace or back to the start pose.
                pushes: list[int | None] = []
                for s in range(K):
                    draw = rng.random()
                    if s > 0 and draw < 0.5:
                        pushes.append(None)
                    elif draw > 0.97:
                        pushes.append(K)
                    elif s > 0 and draw > 0.92:
                        pushes.append(0)
                    else:
                        pushes.append(int(rng.choice([t for t in range(1, K) if t != s])))
                cond = None
                if m > 1 and rng.random() < 0.2:
                    j = int(rng.choice([j for j in range(m) if j != i]))
                    cond = (j, int(rng.integers(K)))
                rules.append(ContactRule(i, tuple(pushes), cond))
            if rules:
                contacts[e] = rules
            if rng.random() < 0.07:
                if static:
                    blocks[e] = [(-1, -1)]  # always blocked
                else:
                    blocks[e] = [(int(rng.integers(m)), int(rng.integers(K)))]
    for i in range(m):
        for t in range(K):
            if m > 1 and rng.random() < 0.3:
                k = int(rng.choice([k for k in range(m) if k != i]))
                if static:
                    cascades[(i, t)] = [CascadeRule(k, frozenset(range(K)), -1)]
                else:
                    fs = frozenset(int(q) for q in rng.choice(K, size=int(rng.integers(1, K + 1)), replace=False))
                    cascades[(i, t)] = [CascadeRule(k, fs, int(rng.integers(1, K)))]
        if static:
            # Static cascades must not depend on arrival state: share the first rule found.
            rule = next((cascades[(i, t)][0] for t in range(K) if (i, t) in cascades), None)
            for t in range(K):
                cascades.pop((i, t), None)
            if rule is not None:
                for t in range(K):
                    cascades[(i, t)] = [rule]
    model = SyntheticModel(m, K, contacts, cascades, blocks, never_disturb, memoize)
    if static:
        model = _StaticCascadeModel(model)

    def edge_length(u: int, w: int) -> float:
        return float(np.linalg.norm(pts[u] - pts[w]))

    graph = RoadmapGraph.of(adj, edge_length=edge_length)
    x0 = model.encode([0] * m)
    return SyntheticInstance(seed, graph, model, risks, start, goal, x0, static, pts)


def hypothesis_variant(model: SyntheticModel, seed: int, change: float = 0.3) -> SyntheticModel:
    """Another physics hypothesis of ``model``'s world: the same objects, states and graph, each contact
    rule's push table redrawn with probability ``change`` (a state that pushed may not, or push elsewhere),
    each block rule dropped or an edge newly blocked with probability ``change / 4``; cascades and the
    never-disturb and target masks kept. Seeded by ``seed``."""
    rng = np.random.default_rng(seed)
    K = model.num_states
    contacts: dict[Edge, list[ContactRule]] = {}
    for e, rules in model.contacts.items():
        out = []
        for r in rules:
            if rng.random() < change:
                push = tuple(
                    (None if s > 0 and rng.random() < 0.4 else int(rng.choice([t for t in range(1, K) if t != s])))
                    for s in range(K)
                )
                r = ContactRule(r.obj, push, r.condition)
            out.append(r)
        contacts[e] = out
    blocks: dict[Edge, list[tuple[int, int]]] = {}
    for e in sorted(set(model.contacts) | set(model.blocks)):
        rule = model.blocks.get(e)
        if rule is not None and rng.random() >= change / 4:
            blocks[e] = rule
        elif rule is None and rng.random() < change / 4:
            blocks[e] = [(int(rng.integers(model.num_objects)), int(rng.integers(K)))]
    return SyntheticModel(
        model.num_objects, K, contacts, model.cascades, blocks, model.never_disturb, model.memoize, model.target
    )


class _StaticCascadeModel(SyntheticModel):
    """Static variant: every rule fires whatever the arrangement; a push advances the object's state
    (0 -> 1 -> ... -> K-1 -> K-2 -> K-1 ...), so the sets stay fixed while arrangements keep changing."""

    def __init__(self, base: SyntheticModel) -> None:
        super().__init__(
            base.num_objects,
            base.num_states,
            base.contacts,
            base.cascades,
            base.blocks,
            base.never_disturb,
            base.memoize,
            base.target,
        )

    def _rollout(self, arrangement: Arrangement, edge: Edge) -> Transition:
        if self.blocks.get(edge):
            return Transition(None, failure="blocked", detail=f"edge {edge} always blocked")
        states = self.decode(arrangement)
        new = list(states)
        direct = moved = 0
        queue: deque[int] = deque()
        for rule in self.contacts.get(edge, ()):
            t = rule.push[states[rule.obj]]
            if t is None:
                raise ValueError(f"static contact rule of object {rule.obj} without a push")  # static pushes never are
            new[rule.obj] = t
            direct |= 1 << rule.obj
            moved |= 1 << rule.obj
            queue.append(rule.obj)
        if not direct:
            return Transition(arrangement, simulated=False)
        while queue:
            i = queue.popleft()
            for c in self.cascades.get((i, 0), ()):
                if moved >> c.target & 1:
                    continue
                new[c.target] = new[c.target] + 1 if new[c.target] + 1 < self.num_states else self.num_states - 2
                moved |= 1 << c.target
                queue.append(c.target)
        return self._verdict(new, direct, moved)


# ----------------------------------------------------------------------------- brute force


@dataclass
class ExhaustiveResult:
    """Full expansion of the augmented state space reachable from the start.

    ``total_to_go[(v, arrangement key, Z)]`` is the least final paid risk over completions from
    that state (risk(Z_goal), inf when the goal is unreachable), i.e. g + h* in the search's terms.
    """

    optimum: float
    total_to_go: dict[tuple[int, bytes, int], float]
    num_states: int
    num_transitions: int


def _successor(tr: Transition) -> Arrangement:
    """X' of a successful transition."""
    if tr.arrangement is None:
        raise ValueError("a successful transition without an arrangement")
    return tr.arrangement


def exhaustive_search(
    graph: RoadmapGraph,
    model: TransitionModel,
    risks: ArrayLike,
    start: int,
    goal: int | Sequence[int],
    x0: Arrangement,
    *,
    paid: int = 0,
    cost_mode: str = "full",
    max_states: int = 2_000_000,
) -> ExhaustiveResult:
    """Simulate every edge from every reachable (v, X, Z); the exact optimum and cost-to-go of every state."""
    graph = RoadmapGraph.of(graph)
    goals = {goal} if isinstance(goal, (int, np.integer)) else set(goal)
    risk = RiskTable(np.asarray(risks, float).tolist(), paid)
    outcomes: dict[tuple[bytes, Edge], Transition] = {}
    arr_of: dict[bytes, Arrangement] = {x0.key: x0}
    s0 = (start, x0.key, paid)
    index = {s0: 0}
    states = [s0]
    succ: list[list[int]] = [[]]
    queue = deque([0])
    transitions = 0
    while queue:
        i = queue.popleft()
        v, xk, z = states[i]
        if v in goals:
            continue  # routes end at the first goal vertex
        for w in graph.neighbors[v]:
            key = (xk, (v, w))
            tr = outcomes.get(key)
            if tr is None:
                tr = model.simulate(arr_of[xk], (v, w))
                outcomes[key] = tr
            if tr.failure is not None:
                continue
            transitions += 1
            charged = tr.direct | tr.cascade if cost_mode == "full" else tr.direct
            nxt = _successor(tr)
            arr_of.setdefault(nxt.key, nxt)
            s2 = (w, nxt.key, z | charged)
            j = index.get(s2)
            if j is None:
                j = len(states)
                if j >= max_states:
                    raise RuntimeError(f"exhaustive search exceeded {max_states} states")
                index[s2] = j
                states.append(s2)
                succ.append([])
                queue.append(j)
            succ[i].append(j)
    # Value of a state = min over goal states reachable from it of risk(Z_goal): propagate goal
    # values backward in increasing order; the first value to reach a state is its minimum.
    pred: list[list[int]] = [[] for _ in states]
    for i, js in enumerate(succ):
        for j in js:
            pred[j].append(i)
    value = [INF] * len(states)
    goal_ids = sorted((risk(s[2]), i) for i, s in enumerate(states) if s[0] in goals)
    for val, gi in goal_ids:
        if value[gi] < INF:
            continue
        value[gi] = val
        stack = [gi]
        while stack:
            j = stack.pop()
            for i in pred[j]:
                if value[i] == INF:
                    value[i] = val
                    stack.append(i)
    table = {s: value[i] for i, s in enumerate(states)}
    return ExhaustiveResult(value[0], table, len(states), transitions)


def simple_path_optimum(
    graph: RoadmapGraph,
    model: TransitionModel,
    risks: ArrayLike,
    start: int,
    goal: int | Sequence[int],
    x0: Arrangement,
    *,
    paid: int = 0,
    cost_mode: str = "full",
) -> float:
    """Least pay-once risk over all *simple* start-goal paths, each simulated edge by edge."""
    return simple_path_reference(graph, model, risks, start, goal, x0, paid=paid, cost_mode=cost_mode)[0]


def simple_path_reference(
    graph: RoadmapGraph,
    model: TransitionModel,
    risks: ArrayLike,
    start: int,
    goal: int | Sequence[int],
    x0: Arrangement,
    *,
    paid: int = 0,
    cost_mode: str = "full",
    z: int | None = None,
    allowed: int | None = None,
) -> tuple[float, float]:
    """Lexicographic optimum (risk, length) over the simple paths from ``start`` that enter only vertices of
    ``allowed`` (default: all but ``start``), from arrangement ``x0`` and paid mask ``z`` (default ``paid``).

    Branch and bound: risk and length never decrease along a path, so cutting a partial path at the
    best complete (risk, length) is exact. ``risks`` are charged except for the objects in ``paid``
    (the episode's Z0), as in the search. Routes end at the first goal vertex.
    """
    graph = RoadmapGraph.of(graph)
    goals = {goal} if isinstance(goal, (int, np.integer)) else set(goal)
    risk = RiskTable(np.asarray(risks, float).tolist(), paid)
    outcomes: dict[tuple[bytes, Edge], Transition] = {}
    best = (INF, INF)
    free = [bool(allowed >> u & 1) if allowed is not None else u != start for u in range(graph.num_vertices)]

    def dfs(v: int, x: Arrangement, z: int, length: float) -> None:
        nonlocal best
        if (risk(z), length) >= best:
            return
        if v in goals:
            best = (risk(z), length)
            return
        for w in graph.neighbors[v]:
            if not free[w]:
                continue
            key = (x.key, (v, w))
            tr = outcomes.get(key)
            if tr is None:
                tr = outcomes[key] = model.simulate(x, (v, w))
            if tr.failure is None:
                charged = tr.direct | tr.cascade if cost_mode == "full" else tr.direct
                free[w] = False
                dfs(w, _successor(tr), z | charged, length + graph.length(v, w))
                free[w] = True

    dfs(start, x0, paid if z is None else z, 0.0)
    return best
