"""The closed-form cycle test: first-order χ² against LM on real cycles, 2-D and 3-D; the detector with and without it."""

from __future__ import annotations

import numpy as np
import pytest

from slam_demo.cycles import Leg, converged_chi2, loop_chi2, loop_corrections
from slam_demo.detect import PASS_BELOW, DetectorState, detect
from slam_demo.io import PoseGraph, load
from slam_demo.noise import calibrated, window
from slam_demo.outliers import inject_outliers, precision_recall
from slam_demo.pipeline import prepare


def converged_score(state: DetectorState, variables: frozenset[int]) -> float:
    """χ² / threshold of G[variables] at a tightly converged LM optimum (from the oracle's solution)."""
    factors = state.nlp.subgraph(state.nlp.induced_constraints(variables))
    start = state.nlp.solve(variables).values.extract(sorted(variables))
    return converged_chi2(factors, start, 1e-12) / state.threshold


def cycles_tested(graph: PoseGraph, limit: int) -> list[tuple[list[Leg], float, float]]:
    """(legs, first-order score, converged LM score) of the first `limit` simple cycles the detector tests on
    `graph`, each score χ² / the test's threshold."""
    found: list[tuple[list[Leg], float, float]] = []

    def observe(state: DetectorState, n: int, path: list[int], variables: frozenset[int]) -> None:
        legs = state.legs(n, path)
        if legs is not None and len(found) < limit:
            found.append((legs, loop_chi2(legs) / state.threshold, converged_score(state, variables)))

    detect(graph, closed_form=False, observe=observe)
    return found


@pytest.fixture(scope="module")
def planar() -> PoseGraph:
    """w10000's first 600 poses with 2 % wrong closures: 2-D cycles short and long."""
    return calibrated(inject_outliers(window(load("w10000.graph"), 600), 30, seed=0).graph)


@pytest.fixture(scope="module")
def spatial() -> PoseGraph:
    """sphere2500's first 400 poses with 2 % wrong closures: 3-D cycles."""
    return calibrated(inject_outliers(window(load("sphere2500.txt"), 400), 8, seed=0).graph)


@pytest.mark.parametrize(("fixture", "tolerance"), [("planar", 0.1), ("spatial", 0.35)])
def test_first_order_chi2_matches_converged_lm_where_the_loop_closes(
    fixture: str, tolerance: float, request: pytest.FixtureRequest
) -> None:
    """Where a cycle of inliers is consistent, first order is within `tolerance` of LM's converged χ² (3-D rotations are
    noisier, so its terms of second order are larger), and every cycle the closed form passes is consistent by LM;
    inconsistent cycles are among them, so neither check is vacuous."""
    cycles = cycles_tested(request.getfixturevalue(fixture), 200)
    linear, converged = np.array([(lin, lm) for _, lin, lm in cycles]).T
    clean = np.array([not any(leg.edge.injected for leg in legs) for legs, _, _ in cycles])
    consistent = (converged <= 1.0) & clean
    assert consistent.sum() > 30 and (~consistent).any()
    assert np.abs(linear[consistent] / converged[consistent] - 1.0).max() < tolerance
    assert (converged[linear <= PASS_BELOW] <= 1.0).all()


def test_reversed_cycle_has_the_same_chi2() -> None:
    """A cycle walked the other way round (every leg inverted, in reverse order) closes with the same χ²."""
    graph = calibrated(window(load("w10000.graph"), 300))
    (legs, _, _), *_ = cycles_tested(graph, 1)
    reversed_legs = [Leg(leg.index, leg.edge, not leg.forward, leg.sigma) for leg in reversed(legs)]
    assert loop_chi2(reversed_legs) == pytest.approx(loop_chi2(legs), rel=1e-9)


def test_closed_form_flags_the_same_closures_with_fewer_solves() -> None:
    graph, planted = prepare("w100.graph", 20, 0)
    solved = detect(graph, closed_form=False)
    fast = detect(graph)
    assert fast.flagged == solved.flagged and precision_recall(fast.flagged, planted) == (1.0, 1.0)
    assert fast.closed_form > 0 and solved.closed_form == 0
    assert fast.solves < solved.solves
    assert PASS_BELOW < 1.0


def test_corrections_close_the_loop_at_the_first_order_cost(planar: PoseGraph) -> None:
    """`loop_corrections` gives `loop_chi2`'s χ²; the corrected measurements close the loop to second order (what
    is left of its error is a small part of it), and the start walked along them costs about that χ²."""
    found: list[tuple[float, float, float, float]] = []

    def observe(state: DetectorState, n: int, path: list[int], variables: frozenset[int]) -> None:
        legs = state.legs(n, path)
        if legs is not None and len(found) < 60:
            chi2, corrections = loop_corrections(legs)
            loop = before = type(legs[0].edge.measured)()
            for leg, delta in zip(legs, corrections):
                z, _ = leg.traversed
                loop, before = loop.compose(z.compose(type(z).Expmap(delta))), before.compose(z)
            factors = state.nlp.subgraph(state.nlp.induced_constraints(variables))
            at_start = 2.0 * factors.error(state.first_order_start(n, path, legs))
            gap = np.linalg.norm(type(loop).Logmap(loop)) / np.linalg.norm(type(before).Logmap(before))
            found.append((chi2, loop_chi2(legs), float(gap), at_start))

    detect(planar, closed_form=False, observe=observe)
    chi2, forward, left, at_start = np.array(found).T
    assert len(found) == 60
    np.testing.assert_allclose(chi2, forward, rtol=1e-9)
    small = chi2 < 50.0
    assert small.sum() > 30
    assert left[small].max() < 0.1
    np.testing.assert_allclose(at_start[small], chi2[small], rtol=0.2)
