"""Batched terms: one factor with the stacked terms' rows, and a packed one with their normal equations."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import Constraint, FactoredNLP, JacobianShapeError, Variable
from gtsam_fnlp.batch import TermBatch
from gtsam_fnlp.factors import Term, hinge, read_vector


def _offset(target: np.ndarray):
    def residual(a: np.ndarray, b: np.ndarray):
        return a - b - target, [np.eye(2), -np.eye(2)]

    return residual


def _upper(bound: float):
    def residual(a: np.ndarray):
        return hinge(a - bound, [np.eye(2)])

    return residual


def _terms(n: int) -> list[Term]:
    """A chain of n 2-D points: offsets between neighbours, upper-bound hinges on each (mostly inactive)."""
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    terms = [
        Term(f"offset{i}", (i, i + 1), (read_vector,) * 2, (2, 2), _offset(np.array([1.0, 0.5])), noise)
        for i in range(n - 1)
    ]
    terms += [
        Term(f"upper{i}", (i,), (read_vector,), (2,), _upper(5.0), gtsam.noiseModel.Isotropic.Sigma(2, 0.01))
        for i in range(n)
    ]
    return terms


def _values(n: int, rng: np.random.Generator, scale: float = 3.0) -> gtsam.Values:
    values = gtsam.Values()
    for i in range(n):
        values.insert(i, rng.normal(size=2) * scale)
    return values


def _normal_equations(factors: list[gtsam.NonlinearFactor], values: gtsam.Values, ordering: gtsam.Ordering):
    """JᵀJ, Jᵀb and ‖b‖² of the factors' linearization at values."""
    graph = gtsam.GaussianFactorGraph()
    for f in factors:
        graph.push_back(f.linearize(values))
    A, b = graph.jacobian(ordering)
    return A.T @ A, A.T @ b, b @ b


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stacked_rows_are_the_terms_own(seed: int) -> None:
    n = 4
    terms = _terms(n)
    values = _values(n, np.random.default_rng(seed))
    batch = TermBatch(terms)
    error, jacobians = batch.evaluate(values)
    for term, (a, b) in zip(terms, batch.spans):
        factor = term.factor()
        np.testing.assert_allclose(error[a:b], factor.unwhitenedError(values), atol=1e-12)
        A, _ = factor.linearize(values).jacobian()  # whitened: A = [J_1 ... J_n] / sigma
        stacked = np.hstack([jacobians[batch.keys.index(key)][a:b] for key in term.keys])
        np.testing.assert_allclose(stacked / term.noise.sigmas()[:, None], A, atol=1e-9)
    assert batch.errors(values)[-1].shape == (2,)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_packed_factor_has_the_terms_normal_equations(seed: int) -> None:
    n = 6  # 5 offsets + 6 hinges: 22 rows over a width of 12, so the batch is packed
    terms = _terms(n)
    batch = TermBatch(terms)
    assert batch.packed and batch.factor().dim() == batch.width + 1
    ordering = gtsam.Ordering()
    for i in range(n):
        ordering.push_back(i)
    for scale in (0.5, 3.0, 8.0):  # few, some and many active hinges: both packings
        values = _values(n, np.random.default_rng(seed), scale)
        H0, g0, e0 = _normal_equations([t.factor() for t in terms], values, ordering)
        H1, g1, e1 = _normal_equations([batch.factor()], values, ordering)
        np.testing.assert_allclose(H1, H0, rtol=1e-9, atol=1e-9 * np.abs(H0).max())
        np.testing.assert_allclose(g1, g0, rtol=1e-9, atol=1e-9 * max(np.abs(g0).max(), 1.0))
        assert e1 == pytest.approx(e0, rel=1e-9)
        assert batch.factor().error(values) == pytest.approx(sum(t.factor().error(values) for t in terms), rel=1e-9)


def test_nlp_solves_batched_terms_as_it_solves_their_factors() -> None:
    n = 5
    terms = _terms(n)
    values = _values(n, np.random.default_rng(3))
    graph = gtsam.NonlinearFactorGraph()
    for t in terms:
        graph.push_back(t.factor())
    variables = [Variable(i, "point", np.zeros(0), f"p{i}") for i in range(n)]
    constraints = [Constraint(i, t.name, t.keys, t.name, batch=0) for i, t in enumerate(terms)]
    batched = FactoredNLP(graph, values, variables, constraints, terms=dict(enumerate(terms)))
    plain = FactoredNLP(graph, values, variables, constraints)
    assert batched.subgraph(range(len(terms))).size() == 1
    assert plain.subgraph(range(len(terms))).size() == len(terms)
    a, b = batched.solve(), plain.solve()
    assert a.feasible and b.feasible
    for _i, (ra, rb) in enumerate(
        zip(
            batched.unwhitened_errors(list(range(len(terms))), a.values),
            plain.unwhitened_errors(list(range(len(terms))), a.values),
        )
    ):
        np.testing.assert_allclose(ra, rb, atol=1e-12)


def test_a_term_given_for_another_factor_is_refused() -> None:
    terms = _terms(3)
    graph = gtsam.NonlinearFactorGraph()
    for t in terms:
        graph.push_back(t.factor())
    variables = [Variable(i, "point", np.zeros(0), f"p{i}") for i in range(3)]
    constraints = [Constraint(i, t.name, t.keys, t.name) for i, t in enumerate(terms)]
    with pytest.raises(Exception, match="reads other keys"):
        FactoredNLP(graph, _values(3, np.random.default_rng(0)), variables, constraints, terms={0: terms[2]})


def test_a_wrong_shaped_term_is_named_inside_a_batch() -> None:
    noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    bad = Term("bad", (0,), (read_vector,), (2,), lambda a: (a, [np.eye(3)]), noise)
    values = _values(1, np.random.default_rng(0))
    with pytest.raises(JacobianShapeError, match="bad"):
        TermBatch([bad, *_terms(1)]).evaluate(values)
