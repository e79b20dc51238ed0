"""Recall where closures have no short trusted cycle: the hop limit must grow when a pass stalls."""

from __future__ import annotations

import pytest

from slam_demo.detect import detect
from slam_demo.io import PoseGraph, load
from slam_demo.noise import calibrated, window
from slam_demo.outliers import inject_outliers, precision_recall
from slam_demo.pipeline import prepare


@pytest.fixture(scope="module")
def w10000_window() -> tuple[PoseGraph, tuple[int, ...]]:
    """w10000's first 1000 poses with 1 % wrong closures (27 of 2775), noise calibrated, seed 0."""
    injection = inject_outliers(window(load("w10000.graph"), 1000), 27, seed=0)
    return calibrated(injection.graph), injection.outliers


def test_fixed_limit_leaves_outliers_untested(w10000_window: tuple[PoseGraph, tuple[int, ...]]) -> None:
    """The old behaviour, kept reachable with longest=max_hops: closures with no 100-hop cycle stay undecided."""
    graph, planted = w10000_window
    result = detect(graph, max_hops=100, longest=100)
    _, recall = precision_recall(result.flagged, planted)
    assert result.untested and recall < 0.9


def test_growing_limit_decides_every_closure(w10000_window: tuple[PoseGraph, tuple[int, ...]]) -> None:
    graph, planted = w10000_window
    result = detect(graph)
    precision, recall = precision_recall(result.flagged, planted)
    assert not result.untested
    assert precision >= 0.95 and recall >= 0.95, (precision, recall)
    assert result.consistent_after


@pytest.mark.parametrize("max_hops", [2, 4])
def test_tiny_first_limit_still_finds_all(max_hops: int) -> None:
    """On w100 a first limit below every closure's cycle decides nothing; doubling it recovers the result."""
    graph, planted = prepare("w100.graph", 10, 0)
    stuck = detect(graph, max_hops=max_hops, longest=max_hops)
    assert len(stuck.untested) == len(graph.loop_closures) and not stuck.flagged
    grown = detect(graph, max_hops=max_hops)
    assert precision_recall(grown.flagged, planted) == (1.0, 1.0)
    assert not grown.untested and grown.consistent_after
