"""A reducer's conflict, confirmed by the full solve before it is returned (see `FeasibilityOracle.screen`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass

from gtsam_fnlp.oracle import FeasibilityOracle

Reducer = Callable[[FeasibilityOracle, Sequence[int]], frozenset[int]]


@dataclass(frozen=True)
class SelfChecking:
    """A reducer that makes the full check of the whole set itself, and only when it must.

    Callers screen G[candidates] with one LM run as for any reducer, but skip the full check
    (the restarts) that a general reducer needs before it starts. `search(oracle, candidates)`
    returns a minimal conflict, or None when G[candidates] is feasible; it runs the full check
    only if no smaller set it tries is infeasible (a domain's temporal prefixes, say). On a
    manipulation plan those restarts are the largest solves of a labelling.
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
    answers, not confirmed). A `SelfChecking` reducer replaces that full check: None from it
    means G[candidates] is feasible.
    """
    if not isinstance(reduce, SelfChecking):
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
