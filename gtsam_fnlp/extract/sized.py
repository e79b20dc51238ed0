"""A reducer chosen by the candidate's size: the deletion filter where it is cheap, QuickXplain where it is not."""

from __future__ import annotations

from collections.abc import Sequence

from gtsam_fnlp.extract.confirmed import Reducer
from gtsam_fnlp.oracle import FeasibilityOracle

# Above this many variables a candidate goes to the large reducer. The deletion filter solves once per variable,
# each time a set of nearly all of them; QuickXplain about k log2(n / k) times for a conflict of k among n.
LARGE_CANDIDATE = 40


def by_size(small: Reducer, large: Reducer, threshold: int = LARGE_CANDIDATE) -> Reducer:
    """`small` on candidates of at most `threshold` variables, `large` on larger ones."""
    if threshold < 1:
        raise ValueError(f"threshold must be >= 1, got {threshold}")

    def reduce(oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int] | None:
        return (large if len(candidates) > threshold else small)(oracle, candidates)

    return reduce
