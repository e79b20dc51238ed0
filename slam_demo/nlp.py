"""A pose graph as the core's FactoredNLP: pose and closure variables; prior, odometry and loop-closure constraints.

Every loop closure n gets a variable of its own, a copy a_n of its far pose (Vertigo's switch
variable, made structural): the closure's factor reads (i, a_n) and a stiff "closure_link"
factor ties a_n to j. The core's subgraphs are variable-induced, so without a_n every cycle's
poses would induce every closure among them, wrong ones included, and on w100 with 20 %
outliers nearly every pose has one: no clean cycle could be chosen. With a_n, a closure is in
G[X'] iff a_n ∈ X', so a conflict names its closures, and a cycle's subgraph holds exactly the
closures its path uses. a_n adds d dims and the link d rows, so the degrees of freedom are those
of the plain graph.

Feasibility is the core's chi-square consistency test (`ChiSquareCriterion`) at a given
confidence, counting the gauge: a subgraph without the prior can be moved rigidly at no cost,
so its residual has 3 (2-D) or 6 (3-D) more degrees of freedom than rows − dims. Without that
a consistent lone cycle fails the 95 % test about 30 % of the time.

Factor n is edge n of the pose graph; then the prior on the first pose; then the links, in
closure order. `closure_key(n)` is a_n's key.
"""

from __future__ import annotations

import gtsam
import numpy as np

from gtsam_fnlp import ChiSquareCriterion, FactoredNLP, LMConfig, RestartConfig, SolverConfig
from slam_demo.io import LOOP_CLOSURE, PoseGraph

PRIOR_SIGMA = 1e-6  # the first pose is fixed: it removes the gauge freedom of the subgraphs that hold it
LINK_STIFFNESS = 10.0  # a_n = j: the link's σ is the closure's / 10 (adds 1 % to its variance; stiffer links, 1e3 or 1e6 ×, left LM crawling on long chains)
LINK = "closure_link"
CLOSURE_VARIABLE = "closure"


def closure_key(n: int) -> int:
    """The key of loop closure n's variable a_n (gtsam symbol 'c' n: never a pose index)."""
    return int(gtsam.symbol("c", n))


def is_closure_key(key: int) -> bool:
    return gtsam.Symbol(key).chr() == ord("c")


def solver_config(confidence: float, gauge_dim: int, seed: int = 0) -> SolverConfig:
    """The oracle's settings for pose graphs: chi-square at `confidence` counting the gauge, no restart.

    Pose-graph LM converges in a few Gauss-Newton-like steps, so a run whose error fell by less
    than 0.1 % over 4 iterations has converged, and restarts from perturbed values bought nothing
    here but time (an inconsistent cycle took 33 iterations with the core's defaults, 3–5 ms).
    It slows as it converges, so a run that its last step's rate would not bring to the
    consistency level by the cap stops there (`LMConfig.stop_out_of_reach`, docs/slam.md).
    """
    criterion = ChiSquareCriterion(confidence, gauge_dim)
    lm = LMConfig(max_iterations=50, stall_window=4, stop_out_of_reach=True)
    return SolverConfig(criterion=criterion, seed=seed, lm=lm, restarts=RestartConfig(count=0))


def build_nlp(graph: PoseGraph, confidence: float = 0.99) -> FactoredNLP:
    """FactoredNLP of `graph` with a closure variable per loop closure (layout in the module docstring)."""
    dim = graph.dim
    between = gtsam.BetweenFactorPose3 if graph.is3d else gtsam.BetweenFactorPose2
    prior = gtsam.PriorFactorPose3 if graph.is3d else gtsam.PriorFactorPose2
    at = graph.initial.atPose3 if graph.is3d else graph.initial.atPose2
    identity = gtsam.Pose3() if graph.is3d else gtsam.Pose2()
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values(graph.initial)
    kinds, names = [], {}
    variable_kinds = {k: "pose" for k in graph.keys}
    links = []
    for n, e in enumerate(graph.edges):
        if e.kind == LOOP_CLOSURE:
            a = closure_key(n)
            values.insert(a, at(e.j))
            variable_kinds[a] = CLOSURE_VARIABLE
            factors.push_back(between(e.i, a, e.measured, e.noise))
            links.append(
                (n, a, e.j, gtsam.noiseModel.Gaussian.SqrtInformation(LINK_STIFFNESS * np.asarray(e.noise.R())))
            )
        else:
            factors.push_back(e.factor())
        kinds.append(e.kind)
        names[n] = f"{e.kind}({e.i},{e.j})"
    first = graph.keys[0]
    names[len(kinds)] = f"prior({first})"
    kinds.append("prior")
    factors.push_back(prior(first, at(first), gtsam.noiseModel.Isotropic.Sigma(dim, PRIOR_SIGMA)))
    for n, a, j, link_noise in links:
        names[len(kinds)] = f"{LINK}({n})"
        kinds.append(LINK)
        factors.push_back(between(a, j, identity, link_noise))
    return FactoredNLP.from_gtsam(
        factors,
        values,
        variable_kinds=variable_kinds,
        constraint_kinds=kinds,
        constraint_names=names,
        config=solver_config(confidence, dim),
    )


def plain_nlp(graph: PoseGraph, confidence: float = 0.99) -> FactoredNLP:
    """FactoredNLP of `graph` as it is: factor n is edge n, then the prior; no closure variables."""
    dim = graph.dim
    prior = gtsam.PriorFactorPose3 if graph.is3d else gtsam.PriorFactorPose2
    at = graph.initial.atPose3 if graph.is3d else graph.initial.atPose2
    factors = graph.factor_graph()
    first = graph.keys[0]
    factors.push_back(prior(first, at(first), gtsam.noiseModel.Isotropic.Sigma(dim, PRIOR_SIGMA)))
    return FactoredNLP.from_gtsam(
        factors,
        graph.initial,
        variable_kinds={k: "pose" for k in graph.keys},
        constraint_kinds=[e.kind for e in graph.edges] + ["prior"],
        config=solver_config(confidence, dim),
    )
