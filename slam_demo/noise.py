"""Noise calibration: the shipped graphs state σ far above their real noise (w100: χ²/dof = 0.002).

Under the stated σ a wrong closure is absorbed by any cycle (σ_θ = 1 rad on w100), so no
consistency test, ours or GNC's, can see it. A robust scale estimate fixes the units: solve
with Cauchy weights on the loop closures (outliers barely pull), take the median normalised
residual of all edges, and shrink every σ by the factor that makes that median a fitted edge's:
the χ²(d) median times the share of the graph's rows that are redundant, (E − V + 1)/E.

The kernel's width is in units of σ·s, so one pass at s = 1 is not robust at all: every
residual lies far inside a kernel as wide as the stated noise, and 20 % outliers inflated
w100's estimate 3.4× (0.148 against 0.043 from the clean graph's χ²/dof), which let wrong
closures hide in long cycles. The estimate is therefore iterated, each pass weighting with the
previous pass's scale, until the scale moves by less than 2 %. Each pass is iteratively
reweighted least squares (Cauchy weights frozen, one least-squares solve from the last pass's
values), and the first weights come from the residuals at the initial values, so no solve ever
sees the wrong closures at full weight: on w10000 a robust-kernel LM pass at the stated σ took
65–217 s, and an unweighted least-squares one with its 1 % outliers did not end in 4 minutes.

The median of fitted residuals is then only near the fitted χ² median (leverage varies from
edge to edge: clean w100 gave 0.0387 where Σχ²/dof gives 0.0434, and under that σ even the
clean graph fails a 99 % test of the whole), so `_refit` drops the closures the robust fit
leaves far outside, solves the rest by least squares and sets σ so that Σχ² is its expectation.

One scale for all axes and kinds: per-axis medians of fitted residuals are not a stable
estimator (an axis that is tightened is fitted better, and the iteration ran away: sphere2500's
z translation went to 1e-5); a scale from short odometry cycles measures the odometry's noise
only (w100: 0.026, a third of the closures' χ²). So one scale leaves a file's anisotropy as it is;
`calibrated` then estimates it, each axis against its own redundancy (`slam_demo.axes`), wherever the
sample has the redundancy for it (`per_axis_by_default`): sphere2500's stated anisotropy is wrong, and
under one scale the detector flags its polar inliers (docs/slam.md).
"""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
from scipy.stats import chi2

from slam_demo.axes import axis_factors, axis_scaled
from slam_demo.io import LOOP_CLOSURE, PoseGraph
from slam_demo.outliers import optimised

KERNEL_WIDTH = 3.0  # Cauchy width, in (scaled) sigmas
PASS_ITERATIONS = 30  # LM cap of one reweighted pass (the next starts where it ended)
WINDOW_POSES = 3000  # graphs with more poses are calibrated on their first WINDOW_POSES poses
# Per-axis calibration by default from this many redundant edges (E − V + 1) of the calibration sample on: w100 has
# 201 and reads P = R = 1.00 with it, the 4-pose toy graph has 2, and its per-axis factors flag an inlier per outlier
AXIS_MIN_REDUNDANCY = 100


def window(graph: PoseGraph, poses: int = WINDOW_POSES) -> PoseGraph:
    """The subgraph on the first `poses` poses: their initial values and the edges among them.

    On w10000 one reweighted pass over the whole graph took 27–131 s; the noise is one scale
    for the whole file, so a window of consecutive poses (odometry chain plus the closures that
    fall inside it, planted outliers included at the same rate) measures it at a fraction of the cost.
    """
    keys = graph.keys[:poses]
    inside = set(keys)
    initial = gtsam.Values()
    at = graph.initial.atPose3 if graph.is3d else graph.initial.atPose2
    for k in keys:
        initial.insert(k, at(k))
    edges = tuple(e for e in graph.edges if e.i in inside and e.j in inside)
    return replace(graph, initial=initial, edges=edges)


def calibration_sample(graph: PoseGraph) -> PoseGraph:
    """What the noise is calibrated on: `window(graph)` for a graph of more than WINDOW_POSES poses, else itself."""
    return window(graph) if len(graph.keys) > WINDOW_POSES else graph


def noise_scale(graph: PoseGraph, passes: int = 8, tolerance: float = 0.02) -> float:
    """Factor s such that σ·s matches the residuals of the robustly solved graph.

    A graph with more than WINDOW_POSES poses is calibrated on `window(graph)` instead.
    """
    return fit_scale(graph, passes, tolerance)[0]


def fit_scale(graph: PoseGraph, passes: int = 8, tolerance: float = 0.02) -> tuple[float, gtsam.Values]:
    """`noise_scale` and the least-squares fit it ends on (of the window's poses, outliers left out)."""
    graph = calibration_sample(graph)
    dim = graph.dim
    redundancy = max(len(graph.edges) - len(graph.keys) + 1, 1) / len(graph.edges)
    target = chi2.ppf(0.5, dim) * redundancy
    closure = np.array([e.kind == LOOP_CLOSURE for e in graph.edges])
    values = graph.initial
    scale, weights = _reweight(graph, values, closure, target)  # from the initial values: no solve yet
    for _ in range(passes):
        weighted = replace(
            graph,
            initial=values,
            edges=tuple(replace(e, noise=_scaled(e.noise, scale / math.sqrt(w))) for e, w in zip(graph.edges, weights)),
        )
        values = optimised(weighted, max_iterations=PASS_ITERATIONS, relative_tol=1e-4)
        new, weights = _reweight(graph, values, closure, target)
        done = abs(new - scale) <= tolerance * scale
        scale = new
        if done:
            break
    return _refit(graph, scale, values)


def _reweight(graph: PoseGraph, values: gtsam.Values, closure: np.ndarray, target: float) -> tuple[float, np.ndarray]:
    """The scale from the median χ² at `values`, and the closures' Cauchy weights under it."""
    stated = np.array([2.0 * e.factor().error(values) for e in graph.edges])  # χ² under the stated σ
    scale = float(min(1e3, max(math.sqrt(float(np.median(stated)) / target), 1e-6)))
    return scale, np.where(closure, 1.0 / (1.0 + stated / scale**2 / KERNEL_WIDTH**2), 1.0)


def _refit(graph: PoseGraph, scale: float, values: gtsam.Values) -> tuple[float, gtsam.Values]:
    """Drop the closures far outside the robust fit, solve the rest, and scale by Σχ²/dof; with that fit."""
    dim = graph.dim
    scaled = _apply(graph, scale)
    limit = chi2.ppf(0.9999, dim)
    kept = tuple(e for e in scaled.edges if e.kind != LOOP_CLOSURE or 2.0 * e.factor().error(values) <= limit)
    fitted = optimised(replace(scaled, initial=values, edges=kept))
    total = sum(2.0 * e.factor().error(fitted) for e in kept)
    dof = dim * max(len(kept) - len(graph.keys) + 1, 1)
    return float(min(1e3, max(scale * math.sqrt(total / dof), 1e-6))), fitted


def per_axis_by_default(graph: PoseGraph) -> bool:
    """Whether `calibrated` estimates each axis too when not told: where the calibration sample has at least
    AXIS_MIN_REDUNDANCY redundant edges, so that every axis's variance component rests on enough of them."""
    sample = calibration_sample(graph)
    return len(sample.edges) - len(sample.keys) + 1 >= AXIS_MIN_REDUNDANCY


def calibrated(graph: PoseGraph, scale: float | None = None, per_axis: bool | None = None) -> PoseGraph:
    """`graph` with every edge's σ multiplied by `scale` (estimated by `noise_scale` when None), then with
    `per_axis` each whitened axis by its variance component (`slam_demo.axes`), estimated on the same window
    (None: `per_axis_by_default`)."""
    if per_axis is None:
        per_axis = per_axis_by_default(graph)
    s, fit = fit_scale(graph) if scale is None else (scale, None)
    out = _apply(graph, s)
    meta = {**graph.meta, "noise_scale": s}
    if per_axis:
        part = calibration_sample(out)
        factors = axis_factors(part, fit if fit is not None else optimised(part))
        out = axis_scaled(out, factors)
        meta["axis_scales"] = factors.tolist()
    return replace(out, meta=meta)


def _apply(graph: PoseGraph, s: float) -> PoseGraph:
    return replace(graph, edges=tuple(replace(e, noise=_scaled(e.noise, s)) for e in graph.edges))


def _scaled(noise: gtsam.noiseModel.Base, s: float) -> gtsam.noiseModel.Base:
    if s == 1.0:
        return noise
    r = np.asarray(noise.R())
    return gtsam.noiseModel.Gaussian.SqrtInformation(r / s)
