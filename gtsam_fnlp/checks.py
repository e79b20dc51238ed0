"""Rules for numeric arguments, checked at the edges with one wording.

The API checks a value with `check` (a `BadArgumentError`, or the error class given, naming the
argument); the CLI turns the same rule into an argparse ``type=`` (`gtsam_fnlp.cli.arg_type`), so
that ``fnlp find --max-conflicts 0`` and ``find_conflicts(max_conflicts=0)`` say the same thing.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

from gtsam_fnlp.errors import BadArgumentError, FnlpError


@dataclass(frozen=True)
class Integer:
    """An integer (not a bool, not a float) of at least `minimum`."""

    minimum: int = 0

    def accepts(self, value: Any) -> bool:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool) and int(value) >= self.minimum

    def parse(self, text: str) -> int:
        return int(text)

    def __str__(self) -> str:
        return f"an integer >= {self.minimum}"


@dataclass(frozen=True)
class Real:
    """A finite real number between `low` and `high`, each end included unless it is open."""

    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False

    def accepts(self, value: Any) -> bool:
        if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value):
            return False
        value = float(value)
        above = value > self.low if self.open_low else value >= self.low
        below = value < self.high if self.open_high else value <= self.high
        return above and below

    def parse(self, text: str) -> float:
        return float(text)

    def __str__(self) -> str:
        if math.isinf(self.high):
            if math.isinf(self.low):
                return "a finite number"
            return f"a finite number {'>' if self.open_low else '>='} {self.low:g}"
        left, right = "(" if self.open_low else "[", ")" if self.open_high else "]"
        return f"a number in {left}{self.low:g}, {self.high:g}{right}"


Rule = Integer | Real

POSITIVE_INT = Integer(1)
NON_NEGATIVE_INT = Integer(0)
POSITIVE = Real(0.0, open_low=True)
NON_NEGATIVE = Real(0.0)
PROBABILITY = Real(0.0, 1.0, open_low=True, open_high=True)  # a confidence: both ends are degenerate
UNIT_INTERVAL = Real(0.0, 1.0)


def check(name: str, value: Any, rule: Rule, error: type[FnlpError] = BadArgumentError) -> Any:
    """`value` when `rule` accepts it, else `error` saying what `name` must be and what it got."""
    if not rule.accepts(value):
        raise error(f"{name} must be {rule}, got {value!r}")
    return value
