"""The contract functions recover planted conflicts exactly, with both general methods."""

from __future__ import annotations

import pytest

from gtsam_fnlp import FactoredNLP, FeasibilityOracle, find_conflicts, verify_conflict
from tests.planted import (
    point2_chain_with_chords,
    pose2_ring,
    pose3_two_priors_and_a_free_chain,
    two_disjoint_conflicts,
)

METHODS = ["deletion", "quickxplain"]
CASES = {
    "point2_chords": point2_chain_with_chords,
    "pose3_priors": pose3_two_priors_and_a_free_chain,
    "two_disjoint": two_disjoint_conflicts,
}


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_all_planted_conflicts_recovered_exactly(case: str, method: str) -> None:
    nlp, planted = CASES[case]()
    conflicts = find_conflicts(nlp, method=method, max_conflicts=10)
    assert {c.variables for c in conflicts} == planted
    for c in conflicts:
        assert c.constraints == frozenset(nlp.induced_constraints(c.variables))
        assert c.stats.solves > 0 and c.stats.seconds > 0
        assert c.method == method
    assert conflicts.stats.solves >= sum(c.stats.solves for c in conflicts)


@pytest.mark.parametrize("method", METHODS)
def test_first_conflict_is_one_planted_and_verified(method: str) -> None:
    nlp, planted = point2_chain_with_chords()
    (conflict,) = find_conflicts(nlp, method=method)
    assert conflict.variables in planted
    assert verify_conflict(nlp, conflict.variables).ok


@pytest.mark.parametrize("method", METHODS)
def test_pose2_ring_is_one_conflict(method: str) -> None:
    g, v = pose2_ring(n=6)
    nlp = FactoredNLP.from_gtsam(g, v)
    (conflict,) = find_conflicts(nlp, method=method, max_conflicts=3)
    assert conflict.variables == frozenset(range(100, 106))
    assert conflict.constraints == frozenset(range(6))


@pytest.mark.parametrize("method", METHODS)
def test_feasible_graph_has_no_conflict_after_one_solve(method: str) -> None:
    g, v = pose2_ring(n=5, bad=False)
    nlp = FactoredNLP.from_gtsam(g, v)
    assert nlp.is_feasible()
    conflicts = find_conflicts(nlp, method=method, max_conflicts=3)
    assert conflicts == [] and conflicts.feasible
    assert conflicts.stats.solves == 1


def test_solve_counts_of_deletion_and_quickxplain() -> None:
    nlp, _ = point2_chain_with_chords()
    qx = find_conflicts(nlp, method="quickxplain")
    dl = find_conflicts(nlp, method="deletion")
    assert qx[0].variables == dl[0].variables == frozenset({3, 4, 5, 6})
    # at most one check of the whole graph, one per variable and the conflict's confirmation
    # (fresh solves of up to confirm_subsets one-smaller subsets, then one multi-start solve);
    # dropping an end of the chain leaves one component, dropping an inner variable splits it
    # and known parts are not re-solved
    assert dl.stats.solves <= len(nlp) + 1 + min(len(dl[0].variables), nlp.config.verify.confirm_subsets) + 1
    assert qx.stats.solves <= dl.stats.solves


def test_oracle_solves_components_apart_and_reuses_them() -> None:
    nlp, _ = two_disjoint_conflicts()
    oracle = FeasibilityOracle(nlp)
    assert not oracle.is_feasible(nlp.keys)
    solves = oracle.solves
    assert solves <= 2  # the two components, smallest first, stopping at the first infeasible
    assert not oracle.is_feasible([1])  # known: a component solved above, or one more solve
    assert not oracle.is_feasible([1, 2, 100])  # contains the infeasible component {1}: no solve
    assert oracle.solves <= solves + 1


def test_induced_subgraph_and_components() -> None:
    nlp, _ = two_disjoint_conflicts()
    assert nlp.induced_constraints([100, 101]) == [0]
    comps = nlp.connected_components()
    assert sorted(sorted(c) for c in comps) == [[1, 2, 3, 4], list(range(100, 106))]
    # removing key 2 cuts the chain 1-2-3-4 into {1} and {3, 4}
    assert sorted(sorted(c) for c in nlp.connected_components([1, 3, 4])) == [[1], [3, 4]]


def test_solve_result_names_the_worst_constraint() -> None:
    nlp, _ = pose3_two_priors_and_a_free_chain()
    result = nlp.solve([1])
    assert not result.feasible
    assert result.worst_constraint in (0, 1)
    assert result.worst_score > 1.0 and result.iterations >= 1 and result.runs == 3
    ok = nlp.solve([2, 3, 4])
    assert ok.feasible and ok.runs == 1 and ok.worst_score <= 1.0
    assert ok.values.atPose3(2) is not None


@pytest.mark.parametrize("case", sorted(CASES))
def test_hitting_set_tree_extends_known_conflicts_as_it_would_have_found_them(case: str) -> None:
    """Seeded with a labelling's first conflict, the tree finds the same conflicts in the same order without
    paying for that one again (a labelling extended, not redone); a known conflict outside the graph is refused."""
    from gtsam_fnlp.extract import enumerate_conflicts, quickxplain

    nlp, planted = CASES[case]()
    fresh_oracle = FeasibilityOracle(nlp)
    fresh = enumerate_conflicts(fresh_oracle, nlp.keys, quickxplain, max_conflicts=10)
    assert {c for c, _ in fresh} == planted
    first = fresh[0][0]
    oracle = FeasibilityOracle(nlp)
    extended = enumerate_conflicts(oracle, nlp.keys, quickxplain, max_conflicts=10, known=[first])
    assert [c for c, _ in extended] == [c for c, _ in fresh]
    assert extended[0][1].solves == 0
    assert oracle.solves < fresh_oracle.solves
    alone = FeasibilityOracle(nlp)
    assert [c for c, _ in enumerate_conflicts(alone, nlp.keys, quickxplain, 1, known=[first])] == [first]
    assert alone.solves == 0
    with pytest.raises(ValueError, match="subset of the candidates"):
        enumerate_conflicts(FeasibilityOracle(nlp), nlp.keys, quickxplain, 10, known=[frozenset({10**6})])
