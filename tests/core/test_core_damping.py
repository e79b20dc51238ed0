"""The LM damping options of `SolverConfig` reach GTSAM and change how LM steps."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import FactoredNLP, LMConfig, RestartConfig, SolverConfig
from gtsam_fnlp.solver import solve_component


def _badly_scaled() -> FactoredNLP:
    """One 2-vector pulled to (1, 1) by a prior whose two rows differ in weight by 10^5."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    v.insert(0, np.zeros(2))
    g.add(gtsam.PriorFactorVector(0, np.ones(2), gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-3, 1e2]))))
    return FactoredNLP.from_gtsam(g, v)


@pytest.mark.parametrize("adaptive", [False, True])
def test_diagonal_damping_solves_a_badly_scaled_prior_in_fewer_iterations(adaptive: bool) -> None:
    nlp = _badly_scaled()
    plain = solve_component(
        nlp, [0], SolverConfig(lm=LMConfig(adaptive_lambda=adaptive), restarts=RestartConfig(count=0))
    )
    scaled = solve_component(
        nlp,
        [0],
        SolverConfig(lm=LMConfig(adaptive_lambda=adaptive, diagonal_damping=True), restarts=RestartConfig(count=0)),
    )
    assert plain.feasible and scaled.feasible
    assert np.allclose(scaled.values.atVector(0), np.ones(2), atol=1e-3)
    # lambda * I swamps the light row's curvature (1e-4) until lambda has shrunk; lambda * diag(JᵀJ) does not
    assert scaled.iterations < plain.iterations


def test_adaptive_lambda_changes_the_damping_schedule() -> None:
    nlp = _badly_scaled()
    fixed = solve_component(nlp, [0], SolverConfig(restarts=RestartConfig(count=0)))
    adaptive = solve_component(
        nlp, [0], SolverConfig(lm=LMConfig(adaptive_lambda=True), restarts=RestartConfig(count=0))
    )
    assert fixed.feasible and adaptive.feasible
    assert adaptive.iterations != fixed.iterations
