"""The ensemble verdict (``RolloutOptions.ensemble`` = n > 1; docs/design.md, "Rollout of an edge", item 4).

The edge is rolled out from X and from n - 1 copies of X nudged by up to ``ensemble_shift`` and
``ensemble_turn`` per object about the vertical, drawn from a generator seeded by (X, e), so the
members are the same in every process. ``vote`` combines the members' transitions into one:
"union" (A and B the unions over the members that did not fail, failure the majority's) or
"mode" (the members' most frequent verdict). The transition model runs the members
(planning/rollout.py); the contact-free shortcut's margin and the certain labels' erosion include
the nudge's reach, so both stay sound for every member.
"""

from __future__ import annotations

import zlib

import numpy as np

from casco_robot.scene import Arrangement
from planning.rollout_options import RolloutError, RolloutOptions
from planning.transition import Edge, Transition


def nudge_arrangement(x: Arrangement, shift: np.ndarray, turn: np.ndarray) -> Arrangement:
    """Each object moved by ``shift[i]`` (m, horizontal) and turned by ``turn[i]`` (rad) about the vertical
    through its origin: a nudge of the scene, not a displacement."""
    c, s = np.cos(turn / 2), np.sin(turn / 2)
    w, a, b, z = (x.quaternions[:, i] for i in range(4))
    q = np.stack([c * w - s * z, c * a - s * b, c * b + s * a, c * z + s * w], axis=1)  # yaw(turn) * q
    p = x.positions.copy()
    p[:, :2] += shift
    return Arrangement(p, q)


def random_nudge(n: int, shift: float, turn: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(shift (n, 2), turn (n,)) uniform over the disk of radius ``shift`` and over [-turn, turn]."""
    r = shift * np.sqrt(rng.uniform(0, 1, n))
    ang = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1), rng.uniform(-turn, turn, n)


def nudge_reach(options: RolloutOptions, object_bounds: np.ndarray) -> float:
    """How far an ensemble nudge can move any point of any object (0 without an ensemble);
    ``object_bounds``: each object's largest vertex distance from its origin."""
    if options.ensemble <= 1 or len(object_bounds) == 0:
        return 0.0
    return options.ensemble_shift + float(object_bounds.max()) * 2.0 * np.sin(options.ensemble_turn / 2.0)


def members(x: Arrangement, edge: Edge, options: RolloutOptions) -> list[Arrangement]:
    """The start arrangements of the ensemble of (X, e): X, then ``ensemble - 1`` nudged copies drawn
    from a generator seeded by (X, e) (deterministic, the same in every process)."""
    xs = [x]
    if options.ensemble > 1:
        rng = np.random.default_rng(zlib.crc32(x.key + np.asarray(edge, dtype="<i8").tobytes()))
        for _ in range(options.ensemble - 1):
            xs.append(nudge_arrangement(x, *random_nudge(len(x), options.ensemble_shift, options.ensemble_turn, rng)))
    return xs


def vote(x: Arrangement, xs: list[Arrangement], trs: list[Transition], how: str) -> Transition:
    """The ensemble verdict from the members' rollouts (``xs[k]`` -> ``trs[k]``).
    "mode": the most frequent member verdict (A, B, failure), ties to the earliest member.
    "union": fails when most members fail (the most frequent reason, ties to the earliest member); else A
    and B are the unions over the members that did not fail, X' is the first such member's outcome with
    the objects it left unmoved at their exact poses in X. The peak force is the largest of all."""
    pairs = list(zip(xs, trs))
    peak = max(tr.peak_force for _, tr in pairs)
    if how == "mode":
        votes = [(tr.direct, tr.cascade, tr.failure) for tr in trs]
        k = max(range(len(votes)), key=lambda i: (votes.count(votes[i]), -i))
        xk, tr = pairs[k]
        if not tr.ok:
            detail = f"{votes.count(votes[k])} of {len(votes)} ensemble rollouts: {tr.detail}"
            return Transition(None, 0, 0, tr.failure, True, detail, peak)
        return Transition(_unnudged(x, xk, tr), tr.direct, tr.cascade, None, True, "", peak)
    failed = [tr for _, tr in pairs if not tr.ok]
    if 2 * len(failed) > len(pairs):
        reasons = [tr.failure for tr in failed]
        reason = max(reasons, key=lambda r: (reasons.count(r), -reasons.index(r)))
        first = next(tr for tr in failed if tr.failure == reason)
        detail = f"{len(failed)} of {len(pairs)} ensemble rollouts failed; first {reason}: {first.detail}"
        return Transition(None, 0, 0, reason, True, detail, peak)
    ok = [(xk, tr) for xk, tr in pairs if tr.ok]
    direct = cascade = 0
    for _, tr in ok:
        direct |= tr.direct
        cascade |= tr.cascade
    cascade &= ~direct
    xk, tr = ok[0]
    return Transition(_unnudged(x, xk, tr), direct, cascade, None, True, "", peak)


def _unnudged(x: Arrangement, xk: Arrangement, tr: Transition) -> Arrangement:
    """X' of the member that started at ``xk``: the objects it left unmoved (snapped to its nudged
    start) are where X has them, so an untouched object never carries a nudge into the next state."""
    out = tr.arrangement
    if out is None:
        raise RolloutError("a successful ensemble member has no arrangement")
    if xk is x:
        return out
    kept = (out.positions == xk.positions).all(axis=1) & (out.quaternions == xk.quaternions).all(axis=1)
    if kept.all():
        return x
    p, q = out.positions.copy(), out.quaternions.copy()
    p[kept], q[kept] = x.positions[kept], x.quaternions[kept]
    return Arrangement(p, q)
