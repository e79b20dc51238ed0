"""Noise calibration: the shipped graphs state σ far above their real noise (w100: χ²/dof = 0.002).

Under the stated σ a wrong closure is absorbed by any cycle (σ_θ = 1 rad on w100), so no
consistency test, ours or GNC's, can see it. A robust scale estimate fixes the units: solve
with a Cauchy kernel on the loop closures (outliers barely pull), take the median normalised
residual of all edges, and shrink every σ by the factor that makes that median the median of
a fitted edge's χ² (the χ²(d) median times the share of the graph's rows that are redundant,
(E − V + 1)/E: residuals at the optimum are smaller than the noise by the fit).

The kernel's width is in units of σ·s, so one pass at s = 1 is not robust at all (every
residual is far inside a kernel as wide as the stated noise, and 20 % outliers inflate the
estimate of w100 by 3.4×). The estimate is therefore iterated: each pass solves with the
kernel at the previous pass's scale, until the scale moves by less than 2 %. Outliers are a
minority, so the median is an inlier's (50 % breakdown point).
"""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
from scipy.stats import chi2

from slam_demo.io import LOOP_CLOSURE, Edge, PoseGraph
from slam_demo.outliers import optimised

KERNEL_WIDTH = 3.0  # Cauchy width, in (scaled) sigmas


def noise_scale(graph: PoseGraph, passes: int = 6, tolerance: float = 0.02) -> float:
    """Factor s <= 1 such that σ·s matches the median residual of the robustly solved graph."""
    dim = 6 if graph.is3d else 3
    redundancy = max(len(graph.edges) - len(graph.keys) + 1, 1) / len(graph.edges)
    target = chi2.ppf(0.5, dim) * redundancy
    scale, values = 1.0, graph.initial
    for _ in range(passes):
        scaled = replace(graph, initial=values, edges=tuple(replace(e, noise=_scaled(e.noise, scale)) for e in graph.edges))
        robust = replace(scaled, edges=tuple(_with_kernel(e) if e.kind == LOOP_CLOSURE else e for e in scaled.edges))
        values = optimised(robust)
        chi = np.array([2.0 * e.factor().error(values) for e in scaled.edges])
        new = scale * math.sqrt(float(np.median(chi)) / target)
        new = float(min(1.0, max(new, 1e-5)))
        done = abs(new - scale) <= tolerance * scale
        scale = new
        if done:
            break
    return scale


def calibrated(graph: PoseGraph, scale: float | None = None) -> PoseGraph:
    """`graph` with every edge's σ multiplied by `scale` (estimated by `noise_scale` when None)."""
    s = noise_scale(graph) if scale is None else scale
    edges = tuple(replace(e, noise=_scaled(e.noise, s)) for e in graph.edges)
    return replace(graph, edges=edges, meta={**graph.meta, "noise_scale": s})


def _scaled(noise: gtsam.noiseModel.Base, s: float) -> gtsam.noiseModel.Base:
    if s == 1.0:
        return noise
    r = np.asarray(noise.R())
    return gtsam.noiseModel.Gaussian.SqrtInformation(r / s)


def _with_kernel(edge: Edge) -> Edge:
    kernel = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(KERNEL_WIDTH), edge.noise)
    return replace(edge, noise=kernel)
