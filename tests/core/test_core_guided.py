"""Alg. 1 with caller-given scores, and the labelled "oracle" bound: correct whatever the scores."""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_fnlp import FactoredNLP, find_conflicts, verify_conflict
from tests.planted import point2_chain_with_chords, pose2_ring, two_disjoint_conflicts


def perfect_scores(nlp, planted):
    bad = set().union(*planted)
    return {k: 0.1 if k in bad else 0.9 for k in nlp.keys}


@pytest.mark.parametrize("reduce", ["deletion", "quickxplain"])
def test_good_scores_cost_few_solves(reduce: str) -> None:
    nlp, planted = two_disjoint_conflicts()
    guided = find_conflicts(nlp, method="guided", scores=perfect_scores(nlp, planted), reduce=reduce)
    assert guided[0].variables == frozenset({1}) and verify_conflict(nlp, guided[0].variables).ok
    # the smallest candidate is the conflict: its screening solve and its full solve, which stands
    # in for the confirmation; nothing to reduce
    assert guided.stats.solves == 2
    nlp, planted = point2_chain_with_chords()
    first = {frozenset({3, 4, 5, 6})}
    guided = find_conflicts(nlp, method="guided", scores=perfect_scores(nlp, first), reduce=reduce)
    plain = find_conflicts(nlp, method=reduce)
    assert guided[0].variables in first
    assert guided.stats.solves < plain.stats.solves


OPTIONS = {
    "paper": {"narrow": False},
    "narrowed": {},
    # conflicts over 3 variables verified with more restarts, so traded for smaller ones; the full check on conflicts
    "smaller_checked_on_conflicts": {"smaller_tries": 2, "check_narrowed": False},
}


@pytest.mark.parametrize("options", OPTIONS.values(), ids=OPTIONS.keys())
@pytest.mark.parametrize("seed", range(5))
def test_random_and_adversarial_scores_still_give_minimal_conflicts(seed: int, options: dict) -> None:
    nlp, planted = point2_chain_with_chords()
    if "smaller_tries" in options:
        nlp.config = nlp.config.replace(verify={"restarts": 1, "restarts_large": 2, "large_conflict": 3})
    rng = np.random.default_rng(seed)
    for scores in (
        {k: float(rng.uniform()) for k in nlp.keys},  # a random model
        {k: 1.0 - v for k, v in perfect_scores(nlp, planted).items()},  # a model that is exactly wrong
    ):
        found = find_conflicts(nlp, method="guided", scores=scores, max_conflicts=3, **options)
        assert found and all(c.variables in planted for c in found)
        assert len({c.variables for c in found}) == len(found)


def test_feasible_nlp_is_reported_feasible() -> None:
    g, v = pose2_ring(n=5, bad=False)
    nlp = FactoredNLP.from_gtsam(g, v)
    found = find_conflicts(nlp, method="guided", scores={k: 0.0 for k in nlp.keys})
    assert found.feasible


def test_labelled_oracle_is_one_solve_plus_a_reduce() -> None:
    nlp, _planted = two_disjoint_conflicts()
    label = frozenset(range(100, 106))
    (c,) = find_conflicts(nlp, method="oracle", label=label)
    assert c.variables == label
    with pytest.raises(TypeError, match="label"):
        find_conflicts(nlp, method="oracle")
    with pytest.raises(ValueError, match="scores lack"):
        find_conflicts(nlp, method="guided", scores={1: 0.5})


@pytest.mark.parametrize("order", ["graph", "score", "score_reversed"])
def test_the_reducer_gets_each_candidate_in_the_asked_order(order: str) -> None:
    from gtsam_fnlp import FeasibilityOracle
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.guided import guided_conflicts

    nlp, planted = point2_chain_with_chords()
    rng = np.random.default_rng(7)
    scores = {k: float(rng.uniform()) for k in nlp.keys}
    seen: list[list[int]] = []

    def recording(oracle, candidates):
        seen.append(list(candidates))
        return quickxplain(oracle, candidates)

    found = guided_conflicts(nlp, FeasibilityOracle(nlp, screen=True), scores, recording, max_conflicts=3, order=order)
    assert found and all(c in planted for c, _ in found) and seen
    for candidates in seen:
        keys = (
            sorted(candidates, key=nlp.keys.index)
            if order == "graph"
            else sorted(candidates, key=lambda k: scores[k], reverse=order == "score_reversed")
        )
        assert candidates == keys
    with pytest.raises(ValueError, match="unknown order 'random'"):
        guided_conflicts(nlp, FeasibilityOracle(nlp), scores, recording, order="random")


def test_narrowing_bisects_to_the_conflict_a_high_score_hid_in_the_whole_graph() -> None:
    """Variable 6 of the chord's cycle {3,4,5,6} scores high, with the chain's ends: the first
    infeasible candidate is the whole chain. Narrowing bisects within it to the cycle before the
    deletion filter, which then pays for 4 variables instead of 10."""
    from gtsam_fnlp import FeasibilityOracle
    from gtsam_fnlp.extract.guided import narrowed

    nlp, _planted = point2_chain_with_chords()
    scores = {k: 0.1 if k in (3, 4, 5) else 0.99 if k == 6 else 0.995 for k in nlp.keys}
    oracle = FeasibilityOracle(nlp, screen=True)
    narrow = narrowed(nlp, oracle, frozenset(nlp.keys), scores)
    assert narrow == frozenset({3, 4, 5, 6}) and not oracle.is_feasible(narrow)
    assert oracle.is_feasible(narrow - {6})  # its last variable is in every conflict within it
    plain = find_conflicts(nlp, method="guided", scores=scores, reduce="deletion", narrow=False)  # the paper's
    narrowed_run = find_conflicts(nlp, method="guided", scores=scores, reduce="deletion")
    assert plain[0].variables == narrowed_run[0].variables == frozenset({3, 4, 5, 6})
    assert verify_conflict(nlp, narrowed_run[0].variables).ok
    assert narrowed_run.stats.solves < plain.stats.solves
    # the full check on the conflict instead of the narrowed set: here the two are one set, and as cheap
    lean = find_conflicts(nlp, method="guided", scores=scores, reduce="deletion", check_narrowed=False)
    assert lean[0].variables == narrowed_run[0].variables
    assert lean.stats.solves <= narrowed_run.stats.solves


def test_narrowing_an_unscreened_candidate_solves_the_whole_only_when_every_prefix_is_feasible() -> None:
    """Alg. 1 narrows a candidate before any solve of it: a proper infeasible prefix implies the whole is
    infeasible, so the whole (LM's costliest run when infeasible) is solved only if no prefix was."""
    from gtsam_fnlp import FeasibilityOracle
    from gtsam_fnlp.extract.guided import narrowed

    nlp, _planted = point2_chain_with_chords()
    scores = {k: 0.1 if k in (3, 4, 5) else 0.99 if k == 6 else 0.995 for k in nlp.keys}
    chain, cycle = frozenset(nlp.keys), frozenset({3, 4, 5, 6})
    oracle = FeasibilityOracle(nlp, screen=True)
    assert narrowed(nlp, oracle, chain, scores, screened=False) == cycle
    assert chain not in oracle._known and chain not in oracle._provisional  # never solved itself
    solved = [*oracle._known, *oracle._provisional]
    assert max(map(len, solved)) == len(cycle)  # galloping: prefixes of 2, then 4 (the cycle), then 3 variables
    assert narrowed(nlp, FeasibilityOracle(nlp, screen=True), cycle - {6}, scores, screened=False) is None
    oracle = FeasibilityOracle(nlp, screen=True)
    assert narrowed(nlp, oracle, cycle, scores, screened=False) == cycle  # its last variable is needed
    assert oracle.known(cycle) is False
    assert narrowed(nlp, FeasibilityOracle(nlp, screen=True), chain, scores) == cycle  # as when screened first


def test_candidates_by_size_solves_the_smallest_candidate_of_a_threshold_first() -> None:
    nlp, _planted = two_disjoint_conflicts()
    ring = frozenset(range(100, 106))
    scores = {k: 0.1 if k in ring else 0.3 if k == 1 else 0.9 for k in nlp.keys}  # both conflicts under δ = 0.5
    by_score = find_conflicts(nlp, method="guided", scores=scores)
    by_size = find_conflicts(nlp, method="guided", scores=scores, candidates_by="size")
    assert by_score[0].variables == ring  # the lowest mean score first
    assert by_size[0].variables == frozenset({1})  # the one-variable candidate first
    assert verify_conflict(nlp, by_size[0].variables).ok
    with pytest.raises(ValueError, match="unknown candidates_by 'biggest'"):
        find_conflicts(nlp, method="guided", scores=scores, candidates_by="biggest")


def test_a_large_conflict_is_traded_for_a_smaller_one_before_its_costlier_verification() -> None:
    """Both planted conflicts score under δ = 0.5 and the ring's candidate comes first. A ring of 6 is a
    large conflict here (more verification restarts than a small one), so `smaller_tries` screens δ's
    candidates without one of its variables and finds the one-variable conflict {1}, which is returned."""
    nlp, _planted = two_disjoint_conflicts()
    ring = frozenset(range(100, 106))
    scores = {k: 0.1 if k in ring else 0.3 if k == 1 else 0.9 for k in nlp.keys}
    nlp.config = nlp.config.replace(verify={"restarts": 1, "restarts_large": 3, "large_conflict": 3})
    plain = find_conflicts(nlp, method="guided", scores=scores)
    smaller = find_conflicts(nlp, method="guided", scores=scores, smaller_tries=1)
    assert plain[0].variables == ring
    assert smaller[0].variables == frozenset({1}) and verify_conflict(nlp, smaller[0].variables).ok
    # asked for both, it returns each once: the ring is not traded again for the conflict already found
    both = find_conflicts(nlp, method="guided", scores=scores, smaller_tries=1, max_conflicts=2)
    assert [c.variables for c in both] == [frozenset({1}), ring]
    # with one restart count for every size nothing is traded: the search is for the verification's sake
    nlp.config = nlp.config.replace(verify={"restarts_large": 0})
    same = find_conflicts(nlp, method="guided", scores=scores, smaller_tries=1)
    assert same[0].variables == ring and same.stats.solves == plain.stats.solves
