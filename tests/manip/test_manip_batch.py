"""A manipulation keyframe solved as one batched factor is the same problem as its constraints' own factors."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import FactoredNLP
from gtsam_fnlp.values import perturbed
from manip_factors.builder import build_nlp
from manip_factors.generate import random_problem
from manip_factors.kernels import COLLISIONS

CASES = [("train", 3), ("blocks", 1000001), ("robots", 2000002), ("actions", 3000003)]


def _batches(nlp: FactoredNLP) -> dict[int, list[int]]:
    groups: dict[int, list[int]] = {}
    for c in nlp.constraints:
        if c.batch is not None:
            groups.setdefault(c.batch, []).append(c.index)
    return groups


def _ordering(keys) -> gtsam.Ordering:
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    return ordering


@pytest.mark.parametrize("setting,seed", CASES)
def test_batched_keyframes_equal_their_constraints(setting: str, seed: int) -> None:
    nlp = build_nlp(*random_problem(setting, seed))
    rng = np.random.default_rng(seed)
    active_collisions = 0
    for scale in (0.0, 0.1, 0.4):  # the warm start, and starts where bodies touch and pass through each other
        values = perturbed(nlp.values, nlp.keys, scale, rng) if scale else nlp.values
        for members in _batches(nlp).values():
            batch, factor = nlp._batch(tuple(members))
            error, jacobians = batch.evaluate(values)
            for index, (a, b) in zip(members, batch.spans):
                own = nlp.graph.at(index)
                np.testing.assert_allclose(error[a:b], own.unwhitenedError(values), rtol=1e-9, atol=1e-9)
                A, _ = own.linearize(values).jacobian()
                sigma = own.noiseModel().sigmas()
                keys = nlp.constraints[index].keys
                stacked = np.hstack([jacobians[batch.keys.index(k)][a:b] for k in keys]) / sigma[:, None]
                np.testing.assert_allclose(stacked, A, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(A).max()))
                if nlp.constraints[index].kind.startswith("Collision") and np.any(error[a:b]):
                    active_collisions += 1
            ordering = _ordering(batch.keys)
            own_graph, packed = gtsam.GaussianFactorGraph(), gtsam.GaussianFactorGraph()
            for index in members:
                own_graph.push_back(nlp.graph.at(index).linearize(values))
            packed.push_back(factor.linearize(values))
            A0, b0 = own_graph.jacobian(ordering)
            A1, b1 = packed.jacobian(ordering)
            H0, H1 = A0.T @ A0, A1.T @ A1
            np.testing.assert_allclose(H1, H0, rtol=1e-9, atol=1e-9 * np.abs(H0).max())
            np.testing.assert_allclose(A1.T @ b1, A0.T @ b0, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(A0.T @ b0).max()))
            assert b1 @ b1 == pytest.approx(b0 @ b0, rel=1e-9, abs=1e-12)
    assert active_collisions > 0  # the kernel's exact path was exercised, not only its skips


def test_collision_kernel_skips_only_inactive_terms() -> None:
    nlp = build_nlp(*random_problem("robots", 2000005))
    rng = np.random.default_rng(0)
    indices = [c.index for c in nlp.constraints if c.kind.startswith("Collision")]
    terms = [nlp.terms[i] for i in indices]
    skipped = 0
    for scale in (0.0, 0.2, 0.5):
        values = perturbed(nlp.values, nlp.keys, scale, rng) if scale else nlp.values
        args = [[read(values, k) for read, k in zip(t.readers, t.keys)] for t in terms]
        for term, a, result in zip(terms, args, COLLISIONS(terms, args)):
            own, _ = term.residual(*a)
            if result is None:
                skipped += 1
                assert not np.any(own), term.name
            else:
                np.testing.assert_array_equal(result[0], own)
    assert skipped > len(terms)  # most pairs are far apart, and the kernel finds that without coal
