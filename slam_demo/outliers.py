"""Wrong loop closures planted from a seed, as Vertigo's generateDataset.py plants them.

A wrong closure claims two poses nearly coincide: translation ~ N(0, `spread` = 0.3 m) per axis,
rotation ~ N(0, 10°) per axis, between random poses ("random") or poses at most 20 apart
("local"). Grouped outliers are `group_size` consecutive closures (i+k, j+k) sharing one
measurement, so they agree with each other. A sample that happens to agree with the map
(its Mahalanobis distance from the optimised original graph under `min_sigma`) would be
an inlier, not an outlier, and is drawn again. The noise model is copied from the graph's
own loop closures, so the outliers cannot be told apart by their covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_fnlp.errors import FnlpError
from slam_demo.io import LOOP_CLOSURE, Edge, PoseGraph, relative_error


class OutlierPlacementError(FnlpError, RuntimeError):
    """The outliers asked for do not fit the graph: too few poses for their groups, or too few pose pairs."""


LOCAL_WINDOW = 20  # Vertigo's neighbourhood of a "local" outlier


@dataclass(frozen=True)
class Injection:
    """A pose graph with planted outliers and the indices (into its edges) of those outliers."""

    graph: PoseGraph
    outliers: tuple[int, ...]


def anchored(graph: PoseGraph, values: gtsam.Values) -> gtsam.NonlinearFactorGraph:
    """The edges' factors and a tight prior holding the first pose at its value in `values` (the gauge)."""
    factors = graph.factor_graph()
    first = graph.keys[0]
    dim = graph.dim
    prior = gtsam.PriorFactorPose3 if graph.is3d else gtsam.PriorFactorPose2
    at = values.atPose3 if graph.is3d else values.atPose2
    factors.push_back(prior(first, at(first), gtsam.noiseModel.Isotropic.Sigma(dim, 1e-6)))
    return factors


def optimised(graph: PoseGraph, max_iterations: int = 100, relative_tol: float = 1e-5) -> gtsam.Values:
    """The least-squares estimate of `graph` (first pose fixed): the reference the outliers must miss."""
    factors = anchored(graph, graph.initial)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(relative_tol)
    return gtsam.LevenbergMarquardtOptimizer(factors, graph.initial, params).optimize()


def _measurement(rng: np.random.Generator, is3d: bool, spread: float) -> gtsam.Pose2 | gtsam.Pose3:
    t = rng.normal(0.0, spread, size=3)
    if not is3d:
        return gtsam.Pose2(t[0], t[1], rng.normal(0.0, math.radians(10.0)))
    r = rng.normal(0.0, math.radians(10.0), size=3)
    return gtsam.Pose3(gtsam.Rot3.RzRyRx(r[0], r[1], r[2]), t)


def _noise(graph: PoseGraph) -> gtsam.noiseModel.Base:
    closures = graph.loop_closures
    return graph.edges[closures[0] if closures else 0].noise


def candidate_pairs(n: int, mode: str) -> int:
    """How many pose pairs (i, j), two or more poses apart (at most `LOCAL_WINDOW` when local), `n` poses offer."""
    farthest = n - 1 if mode == "random" else min(n - 1, LOCAL_WINDOW)
    return sum(n - d for d in range(2, farthest + 1))


def inject_outliers(
    graph: PoseGraph,
    count: int,
    seed: int,
    mode: str = "random",
    group_size: int = 1,
    min_sigma: float = 5.0,
    spread: float = 0.3,
    reference: gtsam.Values | None = None,
) -> Injection:
    """`graph` plus `count` wrong loop closures (in groups of `group_size`), reproducible from `seed`.

    `spread` is the translation std of the claimed relative pose (Vertigo: 0.3 m); tiny graphs,
    whose poses all lie within a few sigma of each other, need a larger one to be wrong at all.
    """
    if mode not in ("random", "local"):
        raise ValueError(f"mode must be 'random' or 'local', got {mode!r}")
    if count < 0 or group_size < 1:
        raise ValueError("count must be >= 0 and group_size >= 1")
    rng = np.random.default_rng(seed)
    keys = graph.keys
    n = len(keys)
    if n < group_size + 3:
        raise OutlierPlacementError(f"{graph.name} has too few poses ({n}) for groups of {group_size}")
    pairs = candidate_pairs(n, mode)
    if count > pairs:
        raise OutlierPlacementError(
            f"{count} outliers do not fit {graph.name}: its {n} poses offer {pairs} pose pairs for {mode} outliers"
        )
    reference = optimised(graph) if reference is None else reference
    noise = _noise(graph)
    planted: set[tuple[int, int]] = set()
    extra: list[Edge] = []
    attempts = 0
    while len(extra) < count:
        attempts += 1
        if attempts > 100 * (count + 1):
            raise OutlierPlacementError(f"could not place {count} outliers on {graph.name}: too few wrong pairs")
        a = int(rng.integers(0, n - group_size + 1))
        if mode == "random":
            b = int(rng.integers(0, n - group_size + 1))
        else:
            b = int(rng.integers(a, min(n - group_size + 1, a + LOCAL_WINDOW + 1)))
        a, b = min(a, b), max(a, b)
        if b - a < 2:
            continue
        measured = _measurement(rng, graph.is3d, spread)
        group = []
        for k in range(min(group_size, count - len(extra))):
            i, j = keys[a + k], keys[b + k]
            edge = Edge(i, j, measured, noise, LOOP_CLOSURE, injected=True)
            if (i, j) in planted or relative_error(edge, reference) < min_sigma**2:
                group = []
                break
            group.append(edge)
        for e in group:
            planted.add((e.i, e.j))
        extra.extend(group)
    start = len(graph.edges)
    suffix = f"+{count}{mode}" + (f"x{group_size}" if group_size > 1 else "")
    return Injection(graph.with_edges(extra, suffix), tuple(range(start, start + len(extra))))


def precision_recall(flagged: set[int] | list[int], outliers: set[int] | tuple[int, ...]) -> tuple[float, float]:
    """Precision and recall of flagged edge indices against the planted outliers (1.0 on empty sets)."""
    flagged, outliers = set(flagged), set(outliers)
    hits = len(flagged & outliers)
    precision = hits / len(flagged) if flagged else 1.0
    recall = hits / len(outliers) if outliers else 1.0
    return precision, recall
