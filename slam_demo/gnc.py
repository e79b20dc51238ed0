"""The baseline: gtsam's GncLMOptimizer with the truncated-least-squares loss on the same graphs.

Odometry and the prior are known inliers; a loop closure is flagged when its final GNC
weight is below 0.5. The inlier threshold is the chi-square quantile at the same confidence
as our detector's. GNC runs in a forked child so a time limit can stop it.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass

import gtsam
import numpy as np

from slam_demo.io import PoseGraph
from slam_demo.nlp import plain_nlp


@dataclass(frozen=True)
class GncResult:
    """Flagged loop closures (edge indices), seconds, and whether GNC finished within the limit."""

    flagged: list[int]
    seconds: float
    finished: bool
    iterations_cap: int


def _run(graph: PoseGraph, confidence: float, max_iterations: int) -> tuple[np.ndarray, float]:
    start = time.perf_counter()
    nlp = plain_nlp(graph, confidence)
    params = gtsam.GncLMParams(gtsam.LevenbergMarquardtParams())
    params.setLossType(gtsam.GncLossType.TLS)
    params.setMaxIterations(max_iterations)
    params.setKnownInliers([n for n, e in enumerate(graph.edges) if e.kind != "loop_closure"] + [len(graph.edges)])
    optimizer = gtsam.GncLMOptimizer(nlp.graph, nlp.values, params)
    optimizer.setInlierCostThresholdsAtProbability(confidence)
    optimizer.optimize()
    return np.asarray(optimizer.getWeights()), time.perf_counter() - start


def _child(conn, graph: PoseGraph, confidence: float, max_iterations: int) -> None:
    conn.send(_run(graph, confidence, max_iterations))
    conn.close()


def gnc_detect(
    graph: PoseGraph, confidence: float = 0.95, time_limit: float = 120.0, max_iterations: int = 100
) -> GncResult:
    """GNC-TLS outliers of `graph`; an empty, unfinished result when it runs past `time_limit` seconds."""
    start = time.perf_counter()
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(child, graph, confidence, max_iterations), daemon=True)
    proc.start()
    child.close()
    answer = parent.recv() if parent.poll(time_limit) else None
    if answer is None:
        proc.kill()
    proc.join()
    if answer is None:
        return GncResult([], time.perf_counter() - start, False, max_iterations)
    weights, seconds = answer  # GNC's own time in the child: the fork and the pipe are not GNC's cost
    flagged = [n for n in graph.loop_closures if weights[n] < 0.5]
    return GncResult(flagged, seconds, True, max_iterations)
