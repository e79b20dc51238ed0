"""A reducer's conflict, confirmed by the full solve before it is returned (see `FeasibilityOracle.screen`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from gtsam_fnlp.oracle import FeasibilityOracle

Reducer = Callable[[FeasibilityOracle, Sequence[int]], frozenset[int]]
SCREENED_ATTEMPTS = 3  # reductions on provisional answers before one on full answers only


def reduce_confirmed(oracle: FeasibilityOracle, reduce: Reducer, candidates: Sequence[int]) -> frozenset[int] | None:
    """A minimal conflict within G[candidates], its infeasibility confirmed; None if G[candidates] is feasible.

    G[candidates] itself is first checked by a full solve (restarts included), so a whole set
    that only looked infeasible to one run is not reduced for nothing. Each failed confirmation
    leaves a certified feasible set behind, which steers the next reduction elsewhere; after
    `SCREENED_ATTEMPTS` the reduction runs without screening.
    """
    with oracle.strict():
        if oracle.is_feasible(candidates):
            return None
    for _ in range(SCREENED_ATTEMPTS if oracle.screen else 0):
        conflict = reduce(oracle, candidates)
        if oracle.confirm(conflict):
            return conflict
    with oracle.strict():
        return reduce(oracle, candidates)
