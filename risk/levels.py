"""Ordinal risk levels and their mapping to planner weights r_i = w_{l_i} (paper, "Semantic Risk Estimation").

Default weights (0, 1, 3, 10, 30), and why:
- negligible = 0: by definition disturbing the object has no consequence, so the planner
  should be indifferent to it; ties between equal-risk paths belong to the optional
  path-length term lambda * L, not to a fake object cost.
- each further level costs about three times the one below (1, 3, 10, 30): one object of a
  level outweighs two of the level below but not four, which matches how people rank
  "a spilled soda" against "a broken wine glass" without letting the ordinal scale turn
  into a near-lexicographic one (x10 per level would make any single high object worth
  more than every low object on a cluttered table).
- critical = 30 is still a soft cost; an object that must never be touched is a hard
  constraint (``MovableObject.never_disturb``), not a large weight.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from casco_robot.errors import ConfigError


class RiskLevel(IntEnum):
    """Consequence of disturbing an object, 0 (nothing happens) .. 4 (severe or dangerous)."""

    NEGLIGIBLE = 0
    LOW = 1
    MEDIUM = 2
    HIGH = 3
    CRITICAL = 4

    @property
    def label(self) -> str:
        return self.name.lower()

    @classmethod
    def parse(cls, value: object) -> RiskLevel:
        """A level from an int 0..4, a digit string, or a name ("high", case-insensitive); ConfigError for
        anything else (a file's field of any type is parsed here)."""
        valid = ", ".join(f"{int(m)}={m.label}" for m in cls)
        if isinstance(value, bool):
            raise ConfigError(f"invalid risk level {value!r}; valid levels are {valid}")
        if isinstance(value, (int, np.integer)):
            if 0 <= int(value) <= 4:
                return cls(int(value))
        elif isinstance(value, str):
            s = value.strip().lower()
            if s.isdecimal() and 0 <= int(s) <= 4:  # isdigit() would let "²" through to a bare ValueError
                return cls(int(s))
            for m in cls:
                if m.label == s:
                    return m
        raise ConfigError(f"invalid risk level {value!r}; valid levels are {valid}")


@dataclass(frozen=True)
class RiskWeights:
    """Weight w_l of each level (r_i = w_{l_i}). Non-negative, finite and non-decreasing in the level.

    Fields: negligible, low, medium, high, critical (see the module docstring for the defaults).
    """

    negligible: float = 0.0
    low: float = 1.0
    medium: float = 3.0
    high: float = 10.0
    critical: float = 30.0

    def __post_init__(self) -> None:
        w = self.as_tuple()
        names = [m.label for m in RiskLevel]
        for name, v in zip(names, w):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ConfigError(f"risk weight '{name}' must be a finite number, got {v!r}")
            if v < 0:
                raise ConfigError(f"risk weight '{name}' must be >= 0, got {v!r}")
            object.__setattr__(self, name, float(v) + 0.0)  # plain floats, -0.0 read as 0.0
        w = self.as_tuple()
        for k in range(1, 5):
            if w[k] < w[k - 1]:
                raise ConfigError(
                    f"risk weights must be non-decreasing in the level: '{names[k]}'={w[k]!r} is below '{names[k - 1]}'={w[k - 1]!r}"
                )

    @classmethod
    def from_sequence(cls, values: Sequence[float]) -> RiskWeights:
        """Weights from five numbers in level order (e.g. parsed from ``"0,1,3,10,30"``)."""
        vals = list(values)
        if len(vals) != 5:
            raise ConfigError(f"risk weights need 5 values (levels 0..4), got {len(vals)}: {vals}")
        out = []
        for m, v in zip(RiskLevel, vals):
            if isinstance(v, str):
                try:
                    v = float(v)
                except ValueError:
                    raise ConfigError(f"risk weight '{m.label}' must be a finite number, got {v!r}") from None
            out.append(v)
        return cls(*out)

    @classmethod
    def parse(cls, text: str) -> RiskWeights:
        """Weights from a comma-separated string of five numbers."""
        try:
            vals = [float(x) for x in text.split(",")]
        except ValueError:
            raise ConfigError(f"risk weights must be 5 comma-separated numbers, got {text!r}") from None
        return cls.from_sequence(vals)

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        return (self.negligible, self.low, self.medium, self.high, self.critical)

    def __getitem__(self, level: int) -> float:
        return float(self.as_tuple()[RiskLevel.parse(level)])

    def as_array(self) -> np.ndarray:
        return np.array(self.as_tuple(), dtype=float)
