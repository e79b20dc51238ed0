"""A pose graph as the core's FactoredNLP: pose variables; prior, odometry and loop-closure constraints.

Feasibility is the core's chi-square consistency test (`ChiSquareCriterion`) at a given
confidence. `CachedChiSquare` is that criterion with its two per-solve costs memoised: gtsam's
`Values.dims()` on the full 10k-pose graph (1.1 ms per call, two calls per solve, measured on
w10000) and scipy's quantile. It also counts the gauge: a subgraph without the prior can be
moved rigidly at no cost, so its residual has `pose_dim` more degrees of freedom than
rows − dims (a lone cycle: 3, not 0, in 2D). Without that a consistent cycle fails the 95 %
test about 30 % of the time. Both belong in the core; see the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import gtsam
from scipy.stats import chi2

from gtsam_fnlp import ChiSquareCriterion, FactoredNLP, SolverConfig
from slam_demo.io import PoseGraph

PRIOR_SIGMA = 1e-6  # the first pose is fixed: it removes the gauge freedom of the subgraphs that hold it


@lru_cache(maxsize=4096)
def _quantile(confidence: float, dof: int) -> float:
    return float(chi2.ppf(confidence, dof))


@dataclass(frozen=True)
class CachedChiSquare(ChiSquareCriterion):
    """`ChiSquareCriterion` with cached dimensions and quantiles, and gauge freedom counted."""

    gauge_dim: int = 3
    prior_factor: int = -1  # index of the factor that anchors the gauge

    def threshold(self, nlp: FactoredNLP, factors: Sequence[int]) -> float:
        cache = nlp.__dict__.setdefault("_chi2_dims", {})
        if not cache:
            cache.update({int(k): int(d) for k, d in nlp.values.dims().items()})
            cache["rows"] = [nlp.graph.at(i).dim() for i in range(nlp.graph.size())]
        rows = sum(cache["rows"][i] for i in factors)
        keys = {k for i in factors for k in nlp.constraints[i].keys}
        dof = rows - sum(cache[k] for k in keys)
        if self.prior_factor not in factors:
            dof += self.gauge_dim * _components(nlp, factors)
        return _quantile(self.confidence, max(dof, 1))


def _components(nlp: FactoredNLP, factors: Sequence[int]) -> int:
    """Connected components of the keys the factors read (small union-find: the subgraph is small)."""
    parent: dict[int, int] = {}

    def find(k: int) -> int:
        while parent.setdefault(k, k) != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i in factors:
        keys = nlp.constraints[i].keys
        for k in keys[1:]:
            parent[find(k)] = find(keys[0])
        find(keys[0])
    return len({find(k) for k in parent})


def solver_config(confidence: float, gauge_dim: int, prior_factor: int, seed: int = 0) -> SolverConfig:
    """The oracle's settings for pose graphs: chi-square at `confidence`, one restart."""
    criterion = CachedChiSquare(confidence, gauge_dim, prior_factor)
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
        config=solver_config(confidence, 6 if graph.is3d else 3, len(graph.edges)),
    )
