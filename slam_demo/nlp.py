"""A pose graph as the core's FactoredNLP: pose variables; prior, odometry and loop-closure constraints.

Feasibility is the core's chi-square consistency test (`ChiSquareCriterion`) at a given
confidence, counting the gauge: a subgraph without the prior can be moved rigidly at no cost,
so its residual has 3 (2-D) or 6 (3-D) more degrees of freedom than rows − dims. Without that
a consistent lone cycle fails the 95 % test about 30 % of the time.
"""

from __future__ import annotations

import gtsam

from gtsam_fnlp import ChiSquareCriterion, FactoredNLP, SolverConfig
from slam_demo.io import PoseGraph

PRIOR_SIGMA = 1e-6  # the first pose is fixed: it removes the gauge freedom of the subgraphs that hold it


def solver_config(confidence: float, gauge_dim: int, seed: int = 0) -> SolverConfig:
    """The oracle's settings for pose graphs: chi-square at `confidence` counting the gauge, one restart."""
    criterion = ChiSquareCriterion(confidence, gauge_dim)
    return SolverConfig(criterion=criterion, max_iterations=50, restarts=1, seed=seed)


def build_nlp(graph: PoseGraph, confidence: float = 0.95) -> FactoredNLP:
    """FactoredNLP whose factor n is edge n of `graph`, plus a prior on the first pose (last factor)."""
    factors = graph.factor_graph()
    first = graph.keys[0]
    if graph.is3d:
        factors.push_back(
            gtsam.PriorFactorPose3(first, graph.initial.atPose3(first), gtsam.noiseModel.Isotropic.Sigma(6, PRIOR_SIGMA))
        )
    else:
        factors.push_back(
            gtsam.PriorFactorPose2(first, graph.initial.atPose2(first), gtsam.noiseModel.Isotropic.Sigma(3, PRIOR_SIGMA))
        )
    kinds = [e.kind for e in graph.edges] + ["prior"]
    names = {n: f"{e.kind}({e.i},{e.j})" for n, e in enumerate(graph.edges)}
    names[len(graph.edges)] = f"prior({first})"
    return FactoredNLP.from_gtsam(
        factors,
        graph.initial,
        variable_kinds={k: "pose" for k in graph.keys},
        constraint_kinds=kinds,
        constraint_names=names,
        config=solver_config(confidence, 6 if graph.is3d else 3),
    )
