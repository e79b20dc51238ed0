"""Graphs of GTSAM built-in factors whose minimal conflicts are known by construction."""

from __future__ import annotations

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP

TIGHT = 1e-3  # penalty-weight sigma: these factors act as constraints


def iso(dim: int, sigma: float = TIGHT) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Isotropic.Sigma(dim, sigma)


def point2_chain_with_chords() -> tuple[FactoredNLP, set[frozenset[int]]]:
    """Chain 0..9 of unit steps, a prior at 0; chord 3→6 says 2 (not 3); prior at 9 says 20.

    Minimal conflicts: the chord's cycle {3,4,5,6}, and the two priors joined through the
    chord path {0,1,2,3,6,7,8,9} (the plain chain path contains the first conflict).
    """
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i in range(10):
        v.insert(i, gtsam.Point2(0.0, 0.0))
    g.add(gtsam.PriorFactorPoint2(0, gtsam.Point2(0, 0), iso(2)))
    for i in range(9):
        g.add(gtsam.BetweenFactorPoint2(i, i + 1, gtsam.Point2(1, 0), iso(2)))
    g.add(gtsam.BetweenFactorPoint2(3, 6, gtsam.Point2(2, 0), iso(2)))
    g.add(gtsam.PriorFactorPoint2(9, gtsam.Point2(20, 0), iso(2)))
    return FactoredNLP.from_gtsam(g, v), {frozenset({3, 4, 5, 6}), frozenset({0, 1, 2, 3, 6, 7, 8, 9})}


def pose2_ring(n: int = 6, offset: int = 100, bad: bool = True) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A ring of n Pose2 Betweens (a hexagon walk); with `bad`, its closing edge is off by 0.5 m."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    step = gtsam.Pose2(1.0, 0.0, 2 * np.pi / n)
    for i in range(n):
        v.insert(offset + i, gtsam.Pose2(0.1 * i, -0.2 * i, 2 * np.pi * i / n + 0.3 * (-1) ** i))
    for i in range(n - 1):
        g.add(gtsam.BetweenFactorPose2(offset + i, offset + i + 1, step, iso(3)))
    closing = gtsam.Pose2(1.5, 0.0, 2 * np.pi / n) if bad else step
    g.add(gtsam.BetweenFactorPose2(offset + n - 1, offset, closing, iso(3)))
    return g, v


def pose3_two_priors_and_a_free_chain() -> tuple[FactoredNLP, set[frozenset[int]]]:
    """Key 1 has two Pose3 priors 1 m apart (conflict {1}); keys 2..4 form a feasible chain off 1."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k in range(1, 5):
        v.insert(k, gtsam.Pose3())
    g.add(gtsam.PriorFactorPose3(1, gtsam.Pose3(gtsam.Rot3.Yaw(0.3), np.array([0.0, 0, 0])), iso(6)))
    g.add(gtsam.PriorFactorPose3(1, gtsam.Pose3(gtsam.Rot3.Yaw(0.3), np.array([1.0, 0, 0])), iso(6)))
    delta = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.2, -0.4, 1.0), np.array([0.5, 0.2, -0.1]))
    for k in range(1, 4):
        g.add(gtsam.BetweenFactorPose3(k, k + 1, delta, iso(6)))
    return FactoredNLP.from_gtsam(g, v), {frozenset({1})}


def two_disjoint_conflicts() -> tuple[FactoredNLP, set[frozenset[int]]]:
    """A bad Pose2 ring (keys 100..105) beside the Pose3 double prior (key 1): two conflicts."""
    g, v = pose2_ring()
    g3 = pose3_two_priors_and_a_free_chain()[0]
    g.push_back(g3.graph)
    v.insert(g3.values)
    return FactoredNLP.from_gtsam(g, v), {frozenset(range(100, 106)), frozenset({1})}
