"""A reducer chosen by the candidate's size reduces as the chosen one does."""

from __future__ import annotations

import pytest

from gtsam_fnlp import FeasibilityOracle
from gtsam_fnlp.extract import deletion_filter, quickxplain
from gtsam_fnlp.extract.sized import by_size
from tests.planted import two_disjoint_conflicts


def _reduced(reduce) -> tuple[frozenset[int], int]:
    nlp, _ = two_disjoint_conflicts()
    oracle = FeasibilityOracle(nlp)
    return reduce(oracle, nlp.keys), oracle.solves


def test_each_size_goes_to_its_reducer() -> None:
    nlp, conflicts = two_disjoint_conflicts()
    n = len(nlp.keys)
    deletion, quick = _reduced(deletion_filter), _reduced(quickxplain)
    assert deletion != quick  # the two are told apart: another conflict, other solves
    assert _reduced(by_size(deletion_filter, quickxplain, threshold=n)) == deletion  # n variables: not above
    assert _reduced(by_size(deletion_filter, quickxplain, threshold=n - 1)) == quick
    assert deletion[0] in conflicts and quick[0] in conflicts


def test_a_threshold_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="threshold"):
        by_size(deletion_filter, quickxplain, threshold=0)
