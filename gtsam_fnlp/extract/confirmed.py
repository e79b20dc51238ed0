"""A reducer's conflict, confirmed by the full solve before it is returned (see `FeasibilityOracle.screen`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass

from gtsam_fnlp.oracle import FeasibilityOracle

Reducer = Callable[[FeasibilityOracle, Sequence[int]], frozenset[int]]


@dataclass(frozen=True)
class SearchFirst:
    """A reducer that also decides feasibility: it may be given a set not known infeasible.

    `search(oracle, candidates)` returns a minimal conflict, or None when G[candidates] is
    feasible, and solves the whole set only when no smaller set it tries is infeasible (a
    domain's temporal prefixes, say). Callers then skip their own check of the whole set,
    which on a manipulation plan is the largest and slowest solve of a labelling.
    """

    search: Callable[[FeasibilityOracle, Sequence[int]], frozenset[int] | None]

    def __call__(self, oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int] | None:
        return self.search(oracle, candidates)
SCREENED_ATTEMPTS = 3  # reductions on provisional answers,
STRICT_ATTEMPTS = 2  # then reductions on full answers only; every one's result is confirmed


def reduce_confirmed(oracle: FeasibilityOracle, reduce: Reducer, candidates: Sequence[int]) -> frozenset[int] | None:
    """A minimal conflict within G[candidates], its infeasibility confirmed; None if G[candidates] is feasible.

    G[candidates] itself is first checked by a full solve (restarts included), so a whole set
    that only looked infeasible to one run is not reduced for nothing. Each reduction's result
    is confirmed (`FeasibilityOracle.confirm`); a failed confirmation leaves a certified feasible
    set behind, which steers the next reduction elsewhere. After `SCREENED_ATTEMPTS` the
    reductions run on full answers only. If no attempt is confirmed, G[candidates] is confirmed
    itself: None when it is feasible after all, else the last conflict (infeasible by full
    answers, not confirmed). A `SearchFirst` reducer replaces the first check: None from it
    means G[candidates] is feasible.
    """
    if not isinstance(reduce, SearchFirst):
        with oracle.strict():
            if oracle.is_feasible(candidates):
                return None
    if not oracle.screen:
        return reduce(oracle, candidates)
    for attempt in range(SCREENED_ATTEMPTS + STRICT_ATTEMPTS):
        with oracle.strict() if attempt >= SCREENED_ATTEMPTS else nullcontext():
            conflict = reduce(oracle, candidates)
        if conflict is None:  # a certified feasible answer on the whole set
            return None
        if oracle.confirm(conflict):
            return conflict
    return conflict if oracle.confirm(candidates) else None
