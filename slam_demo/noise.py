"""Noise calibration: the shipped graphs state σ far above their real noise (w100: χ²/dof = 0.002).

Under the stated σ a wrong closure is absorbed by any cycle (σ_θ = 1 rad on w100), so no
consistency test, ours or GNC's, can see it. A robust scale estimate fixes the units: solve
with a Cauchy kernel on the loop closures (outliers barely pull), take the median normalised
residual of all edges, and shrink every σ by the factor that makes that median the χ²
median. Outliers are a minority, so the median is an inlier's (50 % breakdown point).
"""

from __future__ import annotations

import math
from dataclasses import replace

import gtsam
import numpy as np
from scipy.stats import chi2

from slam_demo.io import LOOP_CLOSURE, Edge, PoseGraph
from slam_demo.outliers import optimised


def noise_scale(graph: PoseGraph) -> float:
    """Factor s <= 1 such that σ·s matches the median residual of the robustly solved graph."""
    robust = replace(graph, edges=tuple(_with_kernel(e) if e.kind == LOOP_CLOSURE else e for e in graph.edges))
    values = optimised(robust)
    dim = 6 if graph.is3d else 3
    chi = np.array([2.0 * e.factor().error(values) for e in graph.edges])
    scale = math.sqrt(float(np.median(chi)) / chi2.ppf(0.5, dim))
    return float(min(1.0, max(scale, 1e-4)))


def calibrated(graph: PoseGraph, scale: float | None = None) -> PoseGraph:
    """`graph` with every edge's σ multiplied by `scale` (estimated by `noise_scale` when None)."""
    s = noise_scale(graph) if scale is None else scale
    edges = tuple(replace(e, noise=_scaled(e.noise, s)) for e in graph.edges)
    return replace(graph, edges=edges, meta={**graph.meta, "noise_scale": s})


def _scaled(noise: gtsam.noiseModel.Base, s: float) -> gtsam.noiseModel.Base:
    r = np.asarray(noise.R())
    return gtsam.noiseModel.Gaussian.SqrtInformation(r / s)




def _with_kernel(edge: Edge) -> Edge:
    kernel = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(1.0), edge.noise)
    return replace(edge, noise=kernel)
