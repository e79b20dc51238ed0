"""The collision kernel's rows are the terms' own: a solve's keyframe batches against each term's pure function."""

from __future__ import annotations

from collections import Counter

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import FactoredNLP
from gtsam_fnlp.batch import TermBatch
from gtsam_fnlp.values import perturbed
from manip_factors import constraints as C
from manip_factors.builder import build_nlp
from manip_factors.generate import random_problem
from manip_factors.geometry import ball_gaps, box_gaps

CASES = [("train", 3), ("train", 1001), ("robots", 2000003), ("actions", 3000003)]
SCALES = (0.0, 0.05, 0.15, 0.3)  # the warm start, then starts where bodies graze, touch and pass through
DRAWS = 2  # perturbed values per scale
ROBOT_KINDS = {
    C.robot_box_collision: "robot-box",
    C.robot_fixed_collision: "robot-fixed",
    C.robot_robot_collision: "robot-robot",
}


def solve_batches(nlp: FactoredNLP) -> list[TermBatch]:
    """The keyframe batches a solve of the whole NLP stacks into single factors."""
    _, groups = nlp._grouped([c.index for c in nlp.constraints])
    return [nlp._batch(members)[0] for members in groups if len(members) > 1]


def own_rows(batch: TermBatch, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
    """The batch's terms' own residuals and Jacobians at `values`, stacked as the batch stacks them."""
    error, jacobian = np.zeros(batch.rows), np.zeros((batch.rows, batch.width))
    columns = np.cumsum((0, *batch.dims))
    for term, (a, b) in zip(batch.terms, batch.spans):
        e, jacobians = term.residual(*(read(values, k) for read, k in zip(term.readers, term.keys)))
        error[a:b] = e
        for key, J in zip(term.keys, jacobians):
            c = batch.keys.index(key)
            jacobian[a:b, columns[c] : columns[c + 1]] = J
    return error, jacobian


def active_robot_terms(batch: TermBatch, error: np.ndarray) -> Counter:
    """How many robot collision terms of the batch have an active row, by kind."""
    found: Counter = Counter()
    for term, (a, b) in zip(batch.terms, batch.spans):
        kind = ROBOT_KINDS.get(getattr(term.residual, "func", None))
        if kind is not None and np.any(error[a:b]):
            found[kind] += 1
    return found


def test_box_gaps_of_many_boxes_are_each_box_alone() -> None:
    """The kernel's gaps over all boxes of a group are, bit for bit, each term's own over its one box."""
    rng = np.random.default_rng(0)
    centres, radii = rng.normal(size=(13, 3)), rng.uniform(0.0, 0.2, 13)
    rotations = np.array([gtsam.Rot3.Expmap(rng.normal(size=3)).matrix() for _ in range(7)])
    translations, halves = rng.normal(size=(7, 3)), rng.uniform(0.01, 0.3, (7, 3))
    many = box_gaps(centres, radii, rotations, translations, halves)
    balls = ball_gaps(centres, radii, translations, halves[:, 0])
    for k in range(7):
        alone = box_gaps(centres, radii, rotations[k : k + 1], translations[k : k + 1], halves[k : k + 1])
        assert np.array_equal(many[:, k : k + 1], alone)
        assert np.array_equal(
            balls[:, k : k + 1], ball_gaps(centres, radii, translations[k : k + 1], halves[k : k + 1, 0])
        )


@pytest.mark.parametrize("setting,seed", CASES)
def test_keyframe_batches_equal_their_terms(setting: str, seed: int) -> None:
    """Every batch a solve makes stacks its terms' own rows, at the warm start and at perturbed values."""
    nlp = build_nlp(*random_problem(setting, seed))
    batches = solve_batches(nlp)
    assert batches
    rng = np.random.default_rng(seed)
    active: Counter = Counter()
    for scale in SCALES:
        for _ in range(DRAWS if scale else 1):
            values = perturbed(nlp.values, nlp.keys, scale, rng) if scale else nlp.values
            for batch in batches:
                error, jacobian = batch.stacked(values)
                own_error, own_jacobian = own_rows(batch, values)
                np.testing.assert_allclose(error, own_error, rtol=0.0, atol=1e-12)
                np.testing.assert_allclose(jacobian, own_jacobian, rtol=0.0, atol=1e-12)
                active += active_robot_terms(batch, own_error)
    assert all(active[kind] > 0 for kind in ROBOT_KINDS.values()), active  # the kernel's own rows were compared
