"""The core's structural indexes answer exactly what a full scan answers.

`FactoredNLP.induced_constraints` files each constraint under one key and
`FeasibilityOracle` files its infeasible sets under their smallest key; both are checked
here against the plain definitions on a real pose graph (w100 with closure variables).
"""

from __future__ import annotations

import random

import pytest

from gtsam_fnlp import FactoredNLP, FeasibilityOracle
from gtsam_fnlp.components import components
from slam_demo.io import load
from slam_demo.nlp import build_nlp


@pytest.fixture(scope="module")
def nlp() -> FactoredNLP:
    return build_nlp(load("w100.graph"))


def _induced_by_scan(nlp: FactoredNLP, chosen: set[int]) -> list[int]:
    return [c.index for c in nlp.constraints if c.keys and all(k in chosen for k in c.keys)]


def _samples(nlp: FactoredNLP, count: int, seed: int) -> list[set[int]]:
    rng = random.Random(seed)
    keys = list(nlp.keys)
    out = []
    for _ in range(count):
        start = rng.randrange(len(keys))
        size = rng.choice([1, 2, 5, 30, 200])
        window = keys[start : start + size]  # poses close in the chain, so many constraints are induced
        out.append(set(window) | set(rng.sample(keys, min(size, len(keys)))))
    return out


def test_induced_constraints_match_a_full_scan(nlp: FactoredNLP) -> None:
    for chosen in _samples(nlp, 200, seed=1):
        assert nlp.induced_constraints(chosen) == _induced_by_scan(nlp, chosen)
        assert nlp.induced_constraints(frozenset(chosen)) == _induced_by_scan(nlp, chosen)
        assert nlp.induced_constraints(list(chosen)) == _induced_by_scan(nlp, chosen)
    assert nlp.induced_constraints() == list(range(len(nlp.constraints)))
    assert nlp.induced_constraints(nlp.keys) == _induced_by_scan(nlp, set(nlp.keys))
    assert nlp.induced_constraints([]) == []


def test_every_constraint_is_owned_once_by_one_of_its_keys(nlp: FactoredNLP) -> None:
    owners = {ci: k for k, owned in nlp._owned.items() for ci in owned}
    assert sorted(owners) == [c.index for c in nlp.constraints if c.keys]
    assert all(owners[c.index] in c.keys for c in nlp.constraints if c.keys)
    assert sum(map(len, nlp._owned.values())) == len(owners)


def test_connected_components_match_union_find_over_a_scan(nlp: FactoredNLP) -> None:
    order = {k: i for i, k in enumerate(nlp.keys)}
    for chosen in _samples(nlp, 100, seed=2):
        nodes = sorted(chosen, key=order.__getitem__)
        edges = [nlp.constraints[ci].keys for ci in _induced_by_scan(nlp, chosen)]
        expected = [frozenset(g) for g in components(nodes, edges)]
        assert nlp.connected_components(chosen) == expected


def _known_by_scan(feasible: list[frozenset[int]], infeasible: list[frozenset[int]], s: frozenset[int]) -> bool | None:
    if any(s <= f for f in feasible):
        return True
    if any(i <= s for i in infeasible):
        return False
    return None


def test_oracle_record_and_known_follow_monotonicity_like_a_list_scan(nlp: FactoredNLP) -> None:
    """Random answers recorded in the oracle and in two plain lists give the same `known` everywhere."""
    oracle = FeasibilityOracle(nlp)
    rng = random.Random(3)
    feasible: list[frozenset[int]] = []
    infeasible: list[frozenset[int]] = []
    sets = [frozenset(s) for s in _samples(nlp, 300, seed=4)]
    for step, s in enumerate(sets):
        answer = rng.random() < 0.4
        oracle.record(s, answer)
        if answer:
            feasible.append(s)
            infeasible = [i for i in infeasible if not i <= s]  # a certified answer overturns the infeasible below it
        else:
            infeasible.append(s)
        for probe in sets[: step + 1][-40:] + [s | frozenset(rng.sample(nlp.keys, 3)), frozenset(list(s)[:2])]:
            exact = probe in {*feasible, *infeasible}
            if not exact:  # an exact record stands as it was given
                assert oracle.known(probe) == _known_by_scan(feasible, infeasible, probe), step
    assert len(oracle._infeasible) == len(set(infeasible))


def test_oracle_subset_index_answers_the_empty_set_and_drops_exactly_the_subsets() -> None:
    from gtsam_fnlp.oracle import _SubsetIndex

    index = _SubsetIndex()
    a, b, c = frozenset({1, 2}), frozenset({2, 3}), frozenset({5})
    for s in (a, b, c):
        index.add(s)
    assert index.any_subset_of(frozenset({1, 2, 9})) and not index.any_subset_of(frozenset({1, 3}))
    assert sorted(map(sorted, index.subsets_of(frozenset({1, 2, 3})))) == [[1, 2], [2, 3]]
    index.drop_subsets_of(frozenset({1, 2, 3}))
    assert list(index) == [c] and len(index) == 1
    index.add(frozenset())
    assert index.any_subset_of(frozenset({42})) and index.subsets_of(frozenset()) == [frozenset()]
