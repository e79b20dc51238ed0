"""A reducer's conflict, confirmed by the full solve before it is returned (see `FeasibilityOracle.screen`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass

from gtsam_fnlp.errors import UnsettledConflictError
from gtsam_fnlp.oracle import FeasibilityOracle

Reducer = Callable[[FeasibilityOracle, Sequence[int]], frozenset[int] | None]  # None: the candidates are feasible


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


def reduce_confirmed(
    oracle: FeasibilityOracle,
    reduce: Reducer,
    candidates: Sequence[int],
    last_resort_strict: int = 0,
    check_candidates: bool = True,
    attempts: tuple[int, int] | None = None,
) -> frozenset[int] | None:
    """A minimal conflict within G[candidates], confirmed and verified; None if G[candidates] is feasible.

    G[candidates] itself is first checked by a full solve (restarts included), so a whole set
    that only looked infeasible to one run is not reduced for nothing. Each reduction's result
    is confirmed (`FeasibilityOracle.confirm`) and verified (`FeasibilityOracle.verify`); a failed
    check leaves a certified feasible set behind, which steers the next reduction elsewhere.
    After the policy's `screened_attempts` (none without screening), `strict_attempts` reductions run on
    full answers only (`attempts`: (screened, strict) in their place). After each refuted conflict, with the config's `retry_from_refuted`, LM starts
    on the whole set from that conflict's solution: None if it solves it; then, once per oracle, the domain's
    search on the whole problem (`FeasibilityOracle.search_whole`): None if it solves it.
    If no attempt survives, G[candidates] is confirmed itself: None when it is feasible after
    all, or when the domain's search solves it; else one more reduction, of the set where the search stalled
    (`_reduce_stalled`), and the search again if those reductions refuted a set where it stalled (a start it did not
    have); else, with more `last_resort_strict` than the config's strict attempts, that many strict
    reductions follow (`reduce_strictly`), and then `UnsettledConflictError`. (The whole set is not
    verified: 12 global restarts of a whole Train plan solved none of three such plans.) A
    `SelfChecking` reducer replaces the first full check: None from it means G[candidates] is feasible.
    `check_candidates=False` moves that full check from G[candidates] to each reduction's conflict, where it
    then stands in for the confirmation, as for a set that is its own
    conflict: for a set already narrowed down from a screened candidate, whose full check on all of it would
    only precede a multi-start confirmation of the smaller conflict inside.
    """
    if check_candidates and not isinstance(reduce, SelfChecking):
        with oracle.strict():
            if oracle.is_feasible(candidates):
                return None
    policy = oracle.config.policy
    screened, strict = attempts or (policy.screened_attempts, policy.strict_attempts)
    total = (screened if oracle.screen else 0) + strict
    for attempt in range(total):
        with oracle.strict() if attempt >= total - strict else nullcontext():
            conflict = reduce(oracle, candidates)
        if conflict is None:  # a certified feasible answer on the whole set
            return None
        if not check_candidates:
            with oracle.strict():
                oracle.is_feasible(conflict)  # a full answer, kept: confirm reads it, or a certificate refutes it
        if oracle.confirm(conflict) and oracle.verify(conflict):
            return conflict
        if oracle.config.policy.retry_from_refuted and oracle.solve_from(candidates, conflict):
            return None  # the refuted conflict's solution led LM to one of the whole set
        if oracle.search_whole():
            return None  # the domain's search solved the whole problem, these candidates with it
    if oracle.search(candidates, afresh=True):  # the domain's search found a solution: feasible, with a certificate
        return None
    conflict = _reduce_stalled(oracle, reduce, candidates)
    if conflict is not None:  # inside the candidates: they are infeasible too, with no need to confirm it
        return conflict
    if oracle.search(candidates, afresh=True):  # again, where the reductions since refuted a set where it stalled
        return None
    if not oracle.confirm(candidates):
        return None
    if last_resort_strict > strict:
        return reduce_strictly(oracle, reduce, candidates, last_resort_strict)
    raise UnsettledConflictError(unsettled_message(oracle, len(candidates), total))


def _reduce_stalled(oracle: FeasibilityOracle, reduce: Reducer, candidates: Sequence[int]) -> frozenset[int] | None:
    """A confirmed and verified conflict inside the set where a failed search stalled (`FeasibilityOracle.stalled`),
    else None.

    A search that solves a plan step by step and fails at one step has found where the plan breaks: the reductions of
    the whole set may have gone for an earlier part that LM only found hard, while the stalled set ends with the step
    that no start solves. Where it stalled at the last step the stalled set is the whole one, and this is one more
    reduction of it, steered away from the refuted conflicts by their certified solutions.
    """
    for _ in range(oracle.config.policy.stalled_attempts):
        stalled = infeasible_stall(oracle, candidates)
        if stalled is None:
            return None
        conflict = reduce(oracle, sorted(stalled))
        if conflict is None:
            return None
        if oracle.confirm(conflict) and oracle.verify(conflict):
            return conflict
    return None


def infeasible_stall(oracle: FeasibilityOracle, candidates: Iterable[int]) -> frozenset[int] | None:
    """Where a failed search of the candidates got stuck (`FeasibilityOracle.stalled`), if LM calls it infeasible
    too, else None: the set a reduction should go for."""
    stalled = oracle.stalled(candidates)
    return None if stalled is None or oracle.is_feasible(stalled) else stalled


def unsettled_message(oracle: FeasibilityOracle, size: int, attempts: int) -> str:
    """Why a set is unsettled, what was tried, and what a user can try next."""
    config = oracle.config
    # what `confirm` ran on the set
    runs = 1 + (config.verify.confirm_restarts if oracle.screen else config.restarts.count)
    tried = [f"{runs} LM starts on the whole set"]
    if config.policy.search is not None:
        tried.append("the domain's search")
    hints = ["more restarts (SolverConfig(verify=VerifyConfig(confirm_restarts=...)))"]
    if not config.policy.strict_attempts:
        hints.append("reductions on full answers (SolverConfig(policy=ExtractionPolicy(strict_attempts=2)): slower)")
    if config.policy.search is None:
        hints.append("a search that knows the problem's structure (SolverConfig(policy=ExtractionPolicy(search=...)))")
    reduced = "the one minimal conflict" if attempts == 1 else f"each of the {attempts} minimal conflicts"
    return (
        f"undecided: LM finds no solution of these {size} variables ({', '.join(tried)}), yet {reduced} reduced "
        f"from them was solved feasible from another start, so no conflict can be shown; the set may well be "
        f"feasible. To try further: {'; '.join(hints)}"
    )


def reduce_strictly(
    oracle: FeasibilityOracle, reduce: Reducer, candidates: Sequence[int], attempts: int
) -> frozenset[int] | None:
    """`reduce_confirmed` again on a set it left unsettled, now with `attempts` reductions on full answers only.

    The last resort of a search with no other set left to try (Alg. 1 on the whole graph, through
    `reduce_confirmed(last_resort_strict=...)`): each strict
    reduction solves with restarts, so a conflict that screening's cheap answers kept refuting can
    settle, or a refuted conflict's solution leads LM to a solution of the whole set (None). The
    screened attempts are not repeated. Raises `UnsettledConflictError` if no attempt settles it.
    """
    if attempts < 1:
        raise ValueError(f"attempts must be >= 1, got {attempts}")
    return reduce_confirmed(oracle, reduce, candidates, attempts=(0, attempts))
