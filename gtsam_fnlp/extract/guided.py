"""Score-guided conflict extraction: the paper's Alg. 1, for any per-variable feasibility score.

A model (the GNN, or anything else) gives each variable a score ŷ_i, its probability of being
feasible. Candidates are the connected components of G[{i : ŷ_i < δ}], solved lowest mean score
first (ties: smaller first); the first infeasible candidate is reduced to a minimal conflict. δ starts at 0.5 and
grows by δ_r = 1.2 until every variable is a candidate, so a wrong model only costs solves:
the result is always a minimal conflict of an infeasible NLP, and "feasible" for a feasible one.
With `max_conflicts` > 1 the loop goes on (no break), skipping candidates that contain a
conflict already found, as the paper's extension does. `narrow` (on by default; off is the
paper's Alg. 1 exactly) searches the threshold within each candidate, in place of its screening solve, before
reducing it (`narrowed`): the δ_r steps are coarse, and a conflict one of whose variables scores high arrives
inside a candidate of most of the graph, which the reducer would pay one solve per variable for.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import UnsettledConflictError
from gtsam_fnlp.extract.confirmed import Reducer, SelfChecking, infeasible_stall, reduce_confirmed
from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.solver import verification_count

DELTA_START = 0.5
DELTA_RATE = 1.2
ORDERS = ("graph", "score", "score_reversed")
CANDIDATE_ORDERS = ("score", "size")  # the candidate of one δ solved first: lowest mean score, or fewest variables
# Strict reductions (`reduce_strictly`) on the whole graph once it is the candidate and unsettled, whatever the
# NLP's config says: nothing else is left, and otherwise the search ends in an `UnsettledConflictError`.
LAST_RESORT_STRICT = 2
# A set to reduce that holds more than this share of the problem's variables is first given to the domain's probe.
SEARCH_SHARE = 0.5


def guided_conflicts(
    nlp: FactoredNLP,
    oracle: FeasibilityOracle,
    scores: Mapping[int, float],
    reduce: Reducer,
    max_conflicts: int = 1,
    delta: float = DELTA_START,
    delta_rate: float = DELTA_RATE,
    order: str = "graph",
    narrow: bool = True,
    last_resort_strict: int = LAST_RESORT_STRICT,
    candidates_by: str = "score",
    smaller_tries: int = 0,
    check_narrowed: bool = True,
    search_share: float | None = SEARCH_SHARE,
) -> list[tuple[frozenset[int], ConflictStats]]:
    """Alg. 1: minimal conflicts of `nlp` found from score-thresholded candidates.

    `order` is how a candidate's variables reach the reducer: "graph" (the NLP's own order),
    "score" (most likely infeasible first: what QuickXplain and the Expert keep from) or
    "score_reversed" (most likely feasible first: what the deletion filter drops first).
    `candidates_by` is which candidate of one δ is solved first: "score" (the lowest mean score; ties: fewer
    variables) or "size" (the fewest variables; ties: the lowest mean score). `narrow` reduces
    `narrowed(candidate)` first, and the whole candidate only if that part turns out feasible or unsettled.
    An unsettled whole graph gets `last_resort_strict` strict reductions (`reduce_strictly`) before the
    search gives up, if the config itself makes fewer; conflicts already found are kept either way.
    `smaller_tries` > 0 looks for a smaller conflict among all of δ's candidates before a large one is checked
    (`preferring_smaller`). `check_narrowed=False` gives the narrowed set's conflict the full check that the
    narrowed set itself gets by default (`reduce_confirmed(check_candidates=False)`).
    A set to reduce of more than `search_share` of the problem's variables first goes to the domain's search
    (`SolverConfig.policy.probe`, else its `search`; None: never): the model found no small infeasible part, LM's
    "infeasible" on most of a problem is its least reliable answer, and reducing most of a problem costs about one
    solve of most of it per variable, where a search that knows the problem's structure may solve it whole in a few.
    Where the search fails, the reducer gets the smaller set it stalled in, if LM calls that infeasible too.
    """
    if delta_rate <= 1.0:
        raise ValueError(f"delta_rate must exceed 1, got {delta_rate}")
    if order not in ORDERS:
        raise ValueError(f"unknown order {order!r}; known: {', '.join(ORDERS)}")
    if candidates_by not in CANDIDATE_ORDERS:
        raise ValueError(f"unknown candidates_by {candidates_by!r}; known: {', '.join(CANDIDATE_ORDERS)}")
    found: list[tuple[frozenset[int], ConflictStats]] = []
    last = oracle.stats()
    everything = False
    while not everything and len(found) < max_conflicts:
        chosen = [k for k in nlp.keys if scores[k] < delta]
        everything = len(chosen) == len(nlp.keys)
        candidates = nlp.connected_components(chosen)
        pool = frozenset(chosen)
        mean = {c: round(sum(scores[k] for k in c) / len(c), 9) for c in candidates}
        candidates.sort(key=lambda c: (mean[c], len(c)) if candidates_by == "score" else (len(c), mean[c]))
        for g in candidates:
            if any(c <= g for c, _ in found):
                continue
            if narrow:
                part = narrowed(nlp, oracle, g, scores, screened=False)
                if part is None:
                    continue  # G[g] is feasible: every prefix was, the whole candidate last
                tries = [part, g]
            elif oracle.is_feasible(g):
                continue
            else:
                tries = [g]
            conflict = None
            reducer = reduce
            if smaller_tries:
                reducer = preferring_smaller(nlp, reduce, pool, scores, order, smaller_tries, [c for c, _ in found])
            for tried in dict.fromkeys(tries):  # the narrowed set first, then (if it differs) the whole candidate
                h = tried
                if search_share is not None and len(h) > search_share * len(nlp.keys):
                    if _probed(oracle, h):
                        continue  # G[h] is feasible, with a certificate
                    h = _stalled_within(oracle, h)
                last_resort = last_resort_strict if everything and h == g else 0  # the whole graph: nothing else left
                try:
                    conflict = reduce_confirmed(
                        oracle,
                        reducer,
                        _ordered(nlp, h, scores, order),
                        last_resort,
                        check_candidates=check_narrowed or h == g,
                    )
                except UnsettledConflictError:
                    if h != g:
                        continue  # the narrowed set is unsettled: reduce the whole candidate
                    if everything and not found:
                        raise  # the whole graph, its last resort spent
                    break  # no conflict of G[g] survived its checks: a larger δ tries other sets (or keep those found)
                if conflict is not None:
                    break  # else: a provisional answer, feasible after all; next, the whole candidate
            if conflict is None:  # G[g] is feasible after all, or unsettled
                continue
            now = oracle.stats()
            found.append((conflict, ConflictStats(now.solves - last.solves, now.seconds - last.seconds)))
            last = now
            if len(found) >= max_conflicts:
                break
        delta *= delta_rate
    return found


def _probed(oracle: FeasibilityOracle, variables: frozenset[int]) -> bool:
    """True iff the config's probe (else its search) solves G[variables], each set it asks for solved afresh."""
    return oracle.search(variables, search=oracle.config.policy.probe, afresh=True)


def _stalled_within(oracle: FeasibilityOracle, variables: frozenset[int]) -> frozenset[int]:
    """The smaller set inside where a failed search of G[variables] got stuck, if LM calls it infeasible too, else
    the set itself: a search that grows the set part by part and no start carries past one part found where it breaks."""
    stalled = infeasible_stall(oracle, variables)
    return variables if stalled is None else stalled


def _ordered(nlp: FactoredNLP, g: frozenset[int], scores: Mapping[int, float], order: str) -> list[int]:
    """The variables of `g` in the reducer's `order` (see `guided_conflicts`); ties keep the graph's order."""
    ordered = [k for k in nlp.keys if k in g]
    if order != "graph":
        ordered.sort(key=lambda k: scores[k], reverse=order == "score_reversed")
    return ordered


def narrowed(
    nlp: FactoredNLP,
    oracle: FeasibilityOracle,
    candidate: frozenset[int],
    scores: Mapping[int, float],
    screened: bool = True,
) -> frozenset[int] | None:
    """The connected part of `candidate` under the smallest score threshold that keeps it infeasible.

    A search over prefixes of the candidate's variables sorted by score (most likely infeasible first):
    G[first lo] is feasible, G[first hi] is not, until hi = lo + 1. Every conflict of G[first hi] then holds
    its last variable, and lies in that variable's connected component (the others are components of the
    feasible G[first lo]). Prefix sizes gallop (2, 4, 8, ...) to the first infeasible one, then bisect:
    about 2 log2 of the conflict's size in solves, where the reducer would pay one per variable of the
    whole candidate, and the infeasible ones (LM runs to its stall rule: the costly answers) are of sets
    not much larger than the conflict. A prefix known from earlier candidates costs nothing. The infeasible
    answers are the oracle's usual (provisional while screening). `screened=False`: G[candidate] has not
    been found infeasible yet; it is solved only if every smaller prefix is feasible (None if it is feasible
    too), as a proper infeasible prefix already implies it. (The measurement behind
    it is in docs/results.md, *Alg. 1's options*.)
    """
    order = _ordered(nlp, candidate, scores, "score")
    lo, hi = 0, len(order) + (0 if screened else 1)
    size = 2
    while size < hi - 1:  # galloping: the first infeasible prefix among sizes 2, 4, 8, ...
        if oracle.is_feasible(order[:size]):
            lo, size = size, 2 * size
        else:
            hi = size
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if oracle.is_feasible(order[:mid]):
            lo = mid
        else:
            hi = mid
    if hi > len(order):
        return None
    last = order[hi - 1]
    return next(c for c in nlp.connected_components(order[:hi]) if last in c)


def preferring_smaller(
    nlp: FactoredNLP,
    reduce: Reducer,
    pool: frozenset[int],
    scores: Mapping[int, float],
    order: str,
    tries: int,
    avoid: Sequence[frozenset[int]] = (),
) -> Reducer:
    """`reduce`, but a conflict that its verification would check with more restarts is first traded for a smaller one.

    A conflict of more than the config's `large_conflict` variables costs `verify.restarts_large` global restarts
    (40 for manipulation against 12), each on a larger set, and is a wider explanation. When the reduction gives
    one, G[pool - {v}] is narrowed for up to `tries` of its variables v, the model's least sure first (`narrowed`
    with `screened=False`: its prefixes searched, the whole solved only if none is infeasible). An infeasible one's
    narrowed set is reduced only if it has fewer variables than the conflict in hand (on the held-out +Actions
    plans, 89 of 1191 solves fewer; the four Train trades measured were kept). The smallest conflict found is
    returned, to be confirmed and verified as any other; a narrowed set holding one of `avoid` (conflicts already
    found) is not reduced again. Every answer here is a screened one: the narrowing's few solves per try, then the
    reduction's, against the restarts they may save. Domain-free: only sizes and scores.
    """

    def search(oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int] | None:
        conflict = reduce(oracle, candidates)
        config = oracle.config
        if conflict is None or verification_count(config, len(conflict)) <= config.verify.restarts:
            return conflict
        best = conflict
        for v in sorted(conflict, key=lambda k: (-scores[k], k))[:tries]:
            within = narrowed(nlp, oracle, pool - {v}, scores, screened=False)
            if within is None or len(within) >= len(best) or any(c <= within for c in avoid):
                continue  # no smaller conflict likely, or the one inside is already found: no reduction paid for it
            smaller = reduce(oracle, _ordered(nlp, within, scores, order))
            if smaller is not None and len(smaller) < len(best):
                best = smaller
        return best

    return SelfChecking(search) if isinstance(reduce, SelfChecking) else search


def labelled_conflict(
    nlp: FactoredNLP, oracle: FeasibilityOracle, label: frozenset[int], reduce: Reducer
) -> list[tuple[frozenset[int], ConflictStats]]:
    """The "oracle" lower bound of Table III: one Solve and one Reduce on a known conflict."""
    missing = [k for k in label if k not in nlp.variables]
    if missing:
        raise ValueError(f"label holds keys the NLP has no variable for: {missing}")
    before = oracle.stats()
    if oracle.is_feasible(label):
        return []
    conflict = reduce_confirmed(oracle, reduce, [k for k in nlp.keys if k in label])
    if conflict is None:
        return []
    now = oracle.stats()
    return [(conflict, ConflictStats(now.solves - before.solves, now.seconds - before.seconds))]
