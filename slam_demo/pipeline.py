"""One detection run end to end: load, plant outliers, calibrate noise, detect, score, optimise."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam

from slam_demo.detect import Detection, detect
from slam_demo.io import PoseGraph, load
from slam_demo.noise import calibrated
from slam_demo.outliers import inject_outliers, optimised, precision_recall


@dataclass
class Run:
    """A graph (outliers planted, noise calibrated), the planted outliers, the detection, the cleaned estimate."""

    graph: PoseGraph
    outliers: tuple[int, ...] | None
    detection: Detection
    estimate: gtsam.Values

    def scores(self) -> tuple[float, float] | None:
        return None if self.outliers is None else precision_recall(self.detection.flagged, self.outliers)


def prepare(
    source: str,
    outliers: int = 0,
    seed: int = 0,
    mode: str = "random",
    group_size: int = 1,
    spread: float = 0.3,
    per_axis: bool | None = None,
) -> tuple[PoseGraph, tuple[int, ...] | None]:
    """Load `source`, plant `outliers` wrong closures (None when 0) and calibrate the noise (`per_axis`: see
    `slam_demo.axes`)."""
    graph = load(source)
    planted = None
    if outliers:
        injection = inject_outliers(graph, outliers, seed, mode=mode, group_size=group_size, spread=spread)
        graph, planted = injection.graph, injection.outliers
    return calibrated(graph, per_axis=per_axis), planted


def run(source: str, outliers: int = 0, seed: int = 0, confidence: float = 0.99, **inject: object) -> Run:
    """Detect the wrong loop closures of `source` and optimise the graph without them."""
    graph, planted = prepare(source, outliers, seed, **inject)  # type: ignore[arg-type]
    detection = detect(graph, confidence)
    return Run(graph, planted, detection, optimised(graph.without(detection.flagged)))
