"""Is a small GTSAM graph feasible, and if not, which smallest part of it is to blame?

Three 2-D points: x1 is pinned at the origin, x2 at (1, 0), and a measurement says x2 lies 3 m
from x1, which no placement meets; x3 hangs off x2 and is innocent. Every factor has a tiny
sigma, so each is a hard constraint, judged by its residual (the default `ResidualCriterion`).

    .venv/bin/python examples/01_feasibility.py
"""

from __future__ import annotations

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP, find_conflicts

HARD = gtsam.noiseModel.Isotropic.Sigma(2, 1e-3)  # a constraint: a penalty factor of small sigma


def tiny_graph() -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Two priors and a measurement that contradict each other, plus one innocent point."""
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPoint2(1, np.array([0.0, 0.0]), HARD))
    graph.add(gtsam.PriorFactorPoint2(2, np.array([1.0, 0.0]), HARD))
    graph.add(gtsam.BetweenFactorPoint2(1, 2, np.array([3.0, 0.0]), HARD))
    graph.add(gtsam.BetweenFactorPoint2(2, 3, np.array([0.0, 1.0]), HARD))
    values = gtsam.Values()
    for key in (1, 2, 3):
        values.insert(key, np.zeros(2))
    return graph, values


def main() -> None:
    """Print the verdict, then every minimal conflict with the factors it holds."""
    graph, values = tiny_graph()
    nlp = FactoredNLP.from_gtsam(graph, values, variable_names={1: "x1", 2: "x2", 3: "x3"})
    print("feasible:", nlp.is_feasible())
    print("without x1:", nlp.is_feasible([2, 3]))
    for conflict in find_conflicts(nlp, method="quickxplain", max_conflicts=3):
        names = sorted(nlp.variables[k].name for k in conflict.variables)
        factors = sorted(nlp.constraints[i].kind for i in conflict.constraints)
        print(f"conflict: variables {names}, factors {factors}, {conflict.stats.solves} solves")


if __name__ == "__main__":
    main()
