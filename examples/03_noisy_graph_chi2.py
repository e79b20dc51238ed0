"""A noisy pose graph judged by the chi-square test, not by residuals.

Real measurements carry noise, so no placement of the poses meets every factor exactly: the
default `ResidualCriterion` (every residual within 1e-3) calls a real noisy graph infeasible.
`ChiSquareCriterion` asks instead whether the graph is *consistent*: 2·error within the
chi-square quantile of its degrees of freedom. A ring of eight Pose2s with noisy odometry and a
correct loop closure passes; one wrong loop closure makes it fail, and the minimal conflicts are
the two cycles that closure closes: the one factor they share is the wrong closure.

    .venv/bin/python examples/03_noisy_graph_chi2.py
"""

from __future__ import annotations

import gtsam
import numpy as np

from gtsam_fnlp import ChiSquareCriterion, FactoredNLP, SolverConfig, find_conflicts

N = 8
SIGMAS = np.array([0.05, 0.05, 0.02])  # x, y (m), theta (rad) of every measurement
NOISE = gtsam.noiseModel.Diagonal.Sigmas(SIGMAS)


def measured(truth: gtsam.Pose2, rng: np.random.Generator) -> gtsam.Pose2:
    """`truth` with the measurement noise added."""
    return truth.compose(gtsam.Pose2.Expmap(rng.normal(0.0, SIGMAS)))


def pose_ring(wrong_closure: bool, seed: int = 0) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """N poses on a circle: a prior on pose 0, noisy odometry, a loop closure N-1 -> 0, maybe a wrong 2 -> 5."""
    rng = np.random.default_rng(seed)
    truth = [
        gtsam.Pose2(np.cos(2 * np.pi * i / N), np.sin(2 * np.pi * i / N), 2 * np.pi * i / N + np.pi / 2)
        for i in range(N)
    ]
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose2(0, truth[0], NOISE))
    for i in range(N):
        j = (i + 1) % N
        graph.add(gtsam.BetweenFactorPose2(i, j, measured(truth[i].between(truth[j]), rng), NOISE))
    if wrong_closure:
        graph.add(gtsam.BetweenFactorPose2(2, 5, gtsam.Pose2(2.0, 0.0, 0.0), NOISE))
    values = gtsam.Values()
    for i, pose in enumerate(truth):
        values.insert(i, pose.compose(gtsam.Pose2(*rng.normal(0.0, 0.1, 3))))
    return graph, values


def main() -> None:
    """The same graphs under both criteria, then the wrong closure's conflict."""
    chi2 = SolverConfig(criterion=ChiSquareCriterion(confidence=0.95, gauge_dim=3))
    graph, values = pose_ring(wrong_closure=False)
    print("consistent ring, residual criterion:", FactoredNLP.from_gtsam(graph, values).is_feasible())
    print("consistent ring, chi-square:", FactoredNLP.from_gtsam(graph, values, config=chi2).is_feasible())
    graph, values = pose_ring(wrong_closure=True)
    nlp = FactoredNLP.from_gtsam(graph, values, config=chi2)
    print("with a wrong closure, chi-square:", nlp.is_feasible())
    conflicts = find_conflicts(nlp, method="quickxplain", max_conflicts=2)
    for conflict in conflicts:
        print("conflict: poses", sorted(conflict.variables), "factors", sorted(conflict.constraints))
    shared = frozenset.intersection(*(c.constraints for c in conflicts))
    named = [f"{nlp.constraints[i].kind} {sorted(nlp.constraints[i].keys)}" for i in sorted(shared)]
    print("in every conflict:", named)


if __name__ == "__main__":
    main()
