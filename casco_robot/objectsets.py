"""Object sets: bitmasks over a scene's movable objects, and their pay-once risk.

Bit i stands for object i in scene order, so a paid set Z, a displaced set A_e | B_e and their
unions are single integer operations. The pay-once risk of a set is the sum of r_i over its
objects, always added in index order: the same set gives the same float wherever it is
computed (search, heuristics, baselines, replay, executor), so equal-risk routes compare
equal and risk() is monotone under set inclusion even in floating point.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import SupportsInt

import numpy as np


def bits(mask: int) -> list[int]:
    """Indices of the set bits of ``mask``, ascending."""
    out: list[int] = []
    i = 0
    while mask:
        if mask & 1:
            out.append(i)
        mask >>= 1
        i += 1
    return out


def mask_of(indices: Iterable[SupportsInt]) -> int:
    """Bitmask with the bits of ``indices`` set (the inverse of :func:`bits`)."""
    m = 0
    for i in indices:
        m |= 1 << int(i)
    return m


def mask_where(flags: np.ndarray) -> int:
    """Bitmask of the True entries of a boolean array in scene order."""
    return mask_of(np.nonzero(flags)[0])


def names_of(mask: int, names: Sequence[str]) -> list[str]:
    """The names of the objects in ``mask`` (``names`` in scene order)."""
    return [names[i] for i in bits(mask)]


def pay_once_risk(mask: int, risks: Sequence[float]) -> float:
    """Sum of r_i over the objects of ``mask``, each once, in index order."""
    value, i = 0.0, 0
    while mask:
        if mask & 1:
            value += float(risks[i])
        mask >>= 1
        i += 1
    return value


class RiskTable:
    """risk(mask) = pay-once risk of the objects of ``mask`` not in the initial paid set Z0, memoized.

    The search and its heuristics call it on every key; the fixed summation order of
    :func:`pay_once_risk` is what their exact comparisons (f >= UB, ties) rely on.
    """

    def __init__(self, risks: Sequence[float], paid0: int = 0) -> None:
        self.risks = [float(r) for r in risks]
        self.paid0 = int(paid0)
        self._memo: dict[int, float] = {}

    def __call__(self, mask: int) -> float:
        value = self._memo.get(mask)
        if value is None:
            value = pay_once_risk(mask & ~self.paid0, self.risks)
            self._memo[mask] = value
        return value
