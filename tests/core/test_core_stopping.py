"""LM's out-of-reach stop: a first run its last step's rate would not bring to the criterion's level stops early,
with the same verdict; restarts, which start far away and may speed up late, run as before."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import ChiSquareCriterion, FactoredNLP, FeasibilityOracle, LMConfig, RestartConfig, SolverConfig
from gtsam_fnlp.solver import solve_component


def _ring(poses: int, wrong: float) -> FactoredNLP:
    """A Pose2 ring from noisy initial values, its closing edge wrong by `wrong` on every axis."""
    rng = np.random.default_rng(0)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.05, 0.05, 0.02]))
    step, pose = gtsam.Pose2(1.0, 0.0, 2 * np.pi / poses), gtsam.Pose2()
    for i in range(poses):
        values.insert(i, pose.compose(gtsam.Pose2(*rng.normal(0.0, 0.1, 3))))
        pose = pose.compose(step)
    for i in range(poses - 1):
        graph.add(gtsam.BetweenFactorPose2(i, i + 1, step, noise))
    graph.add(gtsam.BetweenFactorPose2(poses - 1, 0, step.compose(gtsam.Pose2(wrong, -wrong, wrong)), noise))
    return FactoredNLP.from_gtsam(graph, values)


def _config(on: bool, restarts: int = 0) -> SolverConfig:
    lm = LMConfig(max_iterations=50, stall_window=4, stop_out_of_reach=on)
    return SolverConfig(criterion=ChiSquareCriterion(0.99, 3), lm=lm, restarts=RestartConfig(count=restarts))


@pytest.mark.parametrize("wrong", [0.3, 2.0])
def test_an_inconsistent_ring_stops_sooner_with_the_same_verdict(wrong: float) -> None:
    nlp = _ring(30, wrong)
    plain = solve_component(nlp, list(nlp.keys), _config(False))
    stopped = solve_component(nlp, list(nlp.keys), _config(True))
    assert not plain.feasible and not stopped.feasible
    assert stopped.iterations < plain.iterations
    assert stopped.error == pytest.approx(plain.error, rel=0.05)  # it stops where the error has all but settled


def test_a_consistent_ring_is_still_solved() -> None:
    nlp = _ring(30, 0.0)
    assert solve_component(nlp, list(nlp.keys), _config(True)).feasible


def test_restarts_are_never_stopped_out_of_reach() -> None:
    nlp = _ring(30, 2.0)
    plain = solve_component(nlp, list(nlp.keys), _config(False, restarts=1), runs=[1])
    ruled = solve_component(nlp, list(nlp.keys), _config(True, restarts=1), runs=[1])
    assert ruled.iterations == plain.iterations


def test_the_oracle_keeps_where_a_failed_solve_ended_when_asked() -> None:
    nlp = _ring(12, 2.0)
    nlp.config = _config(True)
    kept = FeasibilityOracle(nlp, infer=False, keep_failed=True)
    assert not kept.is_feasible(nlp.keys)
    ended = kept.failed_values(nlp.keys)
    assert ended is not None and set(ended.keys()) == set(nlp.keys)
    assert nlp.subgraph(nlp.induced_constraints()).error(ended) < nlp.subgraph(nlp.induced_constraints()).error(
        nlp.values
    )
    assert FeasibilityOracle(nlp, infer=False).failed_values(nlp.keys) is None
    assert kept.failed_values(nlp.keys[:3]) is None  # a set never solved
