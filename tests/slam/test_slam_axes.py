"""Per-axis noise calibration: the leverage estimate against the exact hat matrix, and its fixed point on a real graph."""

from __future__ import annotations

import numpy as np

from slam_demo.axes import _components, axis_factors, axis_scaled
from slam_demo.io import load
from slam_demo.noise import calibrated, window
from slam_demo.outliers import anchored, optimised


def test_probed_leverage_matches_the_exact_hat_matrix() -> None:
    """On w100, each axis's Σ(1 − h_ii) from the Rademacher probes is within 3 % of the exact one, so the step
    `_components` takes equals √(Σ r² / redundancy) computed from the dense hat matrix."""
    graph = calibrated(load("w100.graph"), per_axis=False)
    values = optimised(graph)
    A, b = anchored(graph, values).linearize(values).jacobian()
    H = A @ np.linalg.solve(A.T @ A, A.T)
    m = len(graph.edges) * 3
    redundancy = len(graph.edges) - np.diag(H)[:m].reshape(-1, 3).sum(axis=0)
    exact = np.sqrt((b[:m] ** 2).reshape(-1, 3).sum(axis=0) / redundancy)
    probed = _components(graph, values, np.random.default_rng(0))
    np.testing.assert_allclose(probed, exact, rtol=0.03)


def test_axis_factors_reach_their_fixed_point_on_a_cut_of_sphere2500() -> None:
    """After calibration each whitened axis's Σ r² equals its redundancy (the next step is 1 within 2 %), and
    the factors are far from 1: the file's stated anisotropy does not match its residuals."""
    graph = calibrated(window(load("sphere2500.txt"), 500), per_axis=False)
    factors = axis_factors(graph, optimised(graph))
    scaled = axis_scaled(graph, factors)
    step = _components(scaled, optimised(scaled), np.random.default_rng(1))
    np.testing.assert_allclose(step, 1.0, atol=0.02)
    assert factors.max() / factors.min() > 3.0


def test_lone_failures_distrust_only_when_as_significant_as_three() -> None:
    """w10000's first 1000 poses, 1 % wrong closures, noise calibrated per axis: five neighbouring inlier
    closures each fail their one cycle at 1.1-1.3 times the 99 % threshold. A last pass that distrusts on any
    failure flags them (precision 0.84); held to the confidence of three failures, it flags only the planted."""
    from slam_demo.detect import detect
    from slam_demo.outliers import inject_outliers, precision_recall

    injection = inject_outliers(window(load("w10000.graph"), 1000), 27, seed=0)
    result = detect(calibrated(injection.graph, per_axis=True))
    assert precision_recall(result.flagged, injection.outliers) == (1.0, 1.0)
    assert not result.untested and result.consistent_after


def test_per_axis_is_the_default_where_the_graph_has_the_redundancy() -> None:
    from slam_demo.noise import per_axis_by_default

    assert per_axis_by_default(load("w100.graph"))  # 201 redundant edges
    assert not per_axis_by_default(load("noisyToyGraph.txt"))  # 2
    assert "axis_scales" in calibrated(load("w100.graph")).meta
    assert "axis_scales" not in calibrated(load("noisyToyGraph.txt")).meta
