"""Allowed ranges of values, each with the reason it follows from.

A :class:`Bound` is an interval (closed, or open at either end) with a unit
and a one-phrase reason. :mod:`rplan.physics.param_ranges` derives the ranges of
the physics parameters from each other (:func:`rplan.physics.param_ranges.ranges`),
:mod:`rplan.physics.configs` those of the episode-configuration columns, and
the pipeline's spec those of its keys; every refusal reads
``VALUE is not in RANGE UNIT: REASON`` (:meth:`Bound.refusal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Largest count a 32-bit signed integer holds (pymunk's iteration count, numpy int32 indices).
INT32_MAX = 2**31 - 1
#: Largest seed numpy's legacy RandomState and scikit-learn's ``random_state`` accept.
SEED_MAX = 2**32 - 1


def fmt(x: float | int) -> str:
    """A number as a refusal shows it: ints in full, floats in 6 significant digits."""
    if isinstance(x, bool) or not isinstance(x, float):
        return str(x)
    return "inf" if math.isinf(x) and x > 0 else "-inf" if math.isinf(x) else f"{x:.6g}"


@dataclass(frozen=True)
class Bound:
    """``lo <= x <= hi`` (``<`` at an open end); ``why`` says what the range follows from."""

    lo: float
    hi: float
    why: str
    unit: str = ""
    open_lo: bool = False
    open_hi: bool = False

    def contains(self, x: float) -> bool:
        above = x > self.lo if self.open_lo else x >= self.lo
        below = x < self.hi if self.open_hi else x <= self.hi
        return bool(above and below)

    def __str__(self) -> str:
        lo, hi = "(" if self.open_lo else "[", ")" if self.open_hi else "]"
        return f"{lo}{fmt(self.lo)}, {fmt(self.hi)}{hi}{' ' + self.unit if self.unit else ''}"

    def refusal(self, x: float) -> str:
        """The one-line reason ``x`` is refused (without the key: the caller names it)."""
        return f"{fmt(x)} is not in {self}: {self.why}"
