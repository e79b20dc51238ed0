"""Property tests on random graphs: every conflict returned is infeasible and minimal."""

from __future__ import annotations

import gtsam
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gtsam_fnlp import FactoredNLP, find_conflicts, verify_conflict
from tests.planted import iso


@st.composite
def random_point2_graphs(draw: st.DrawFn) -> FactoredNLP:
    """Point2 variables with priors and Betweens, some measurements corrupted (linear: exact oracle)."""
    n = draw(st.integers(3, 7))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    truth = rng.normal(0, 2, size=(n, 2))
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i in range(n):
        v.insert(i, gtsam.Point2(*rng.normal(0, 1, 2)))
    edges = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), min_size=2, max_size=10))
    priors = draw(st.lists(st.integers(0, n - 1), min_size=0, max_size=3))
    corrupt = draw(st.lists(st.booleans(), min_size=len(edges) + len(priors), max_size=len(edges) + len(priors)))
    for (i, j), bad in zip(edges, corrupt):
        if i == j:
            continue
        meas = truth[j] - truth[i] + (rng.normal(0, 1, 2) if bad else 0)
        g.add(gtsam.BetweenFactorPoint2(i, j, gtsam.Point2(*meas), iso(2)))
    for i, bad in zip(priors, corrupt[len(edges) :]):
        g.add(gtsam.PriorFactorPoint2(i, gtsam.Point2(*(truth[i] + (rng.normal(0, 1, 2) if bad else 0))), iso(2)))
    if g.size() == 0:
        g.add(gtsam.PriorFactorPoint2(0, gtsam.Point2(*truth[0]), iso(2)))
    return FactoredNLP.from_gtsam(g, v)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(nlp=random_point2_graphs(), method=st.sampled_from(["deletion", "quickxplain"]))
def test_every_conflict_is_infeasible_and_minimal(nlp: FactoredNLP, method: str) -> None:
    conflicts = find_conflicts(nlp, method=method, max_conflicts=4)
    assert conflicts.feasible == nlp.is_feasible()
    for c in conflicts:
        check = verify_conflict(nlp, c.variables)
        assert check.infeasible, f"{method} returned a feasible set {sorted(c.variables)}"
        assert check.minimal, f"{method}: {check.needless} can be dropped from {sorted(c.variables)}"
    for a in conflicts:
        for b in conflicts:
            assert a is b or not (a.variables <= b.variables), "a conflict contains another"


@settings(max_examples=15, deadline=None)
@given(nlp=random_point2_graphs())
def test_both_methods_find_the_same_set_of_conflicts_when_enumerating_all(nlp: FactoredNLP) -> None:
    found = [
        {c.variables for c in find_conflicts(nlp, method=m, max_conflicts=50)} for m in ("deletion", "quickxplain")
    ]
    assert found[0] == found[1]
