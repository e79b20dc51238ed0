"""Per-axis noise: variance components of the whitened residual's axes, each against its own redundancy.

One scale (`slam_demo.noise`) keeps a file's stated anisotropy, and sphere2500's is wrong: at the
optimum of the clean graph under the scaled noise, Σχ² is 2.1 × its dof, and the whitened mean squares
per axis are 0.34–0.47 for rotation but 3.4, 1.6 and 0.1 for translation, where each should be near the
graph's redundancy, 0.5. Inliers on its polar rings then fail their cycles and are flagged.

Each axis a gets the factor f_a = √(Σ_{rows of a} r_i² / Σ_{rows of a} (1 − h_ii)), h_ii the hat
matrix's diagonal (leverage): the variance component estimate of Förstner, iterated to a fixed point.
Dividing by a uniform redundancy instead runs away (a tightened axis fits better, so it looks less
noisy still: sphere2500's z went to 0.001 in 5 passes). The per-axis sums of leverage are the traces
tr(P_a H), estimated with seeded Rademacher probes z: E[z_i (H z)_i] = h_ii, one sparse solve with the
normal matrix per probe, all axes from the same probes.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import splu
from scipy.stats import chi2

from slam_demo.io import LOOP_CLOSURE, PoseGraph
from slam_demo.outliers import anchored, optimised

PASSES = 20  # at most this many re-estimates; each multiplies the factors by its own
TOLERANCE = 0.005  # done when no axis moves by more than this (relative)
PROBES = 64  # Rademacher probes of the leverage traces per pass
KEEP = 0.9999  # a closure beyond this χ² quantile under the current noise is left out of a pass


def axis_scaled(graph: PoseGraph, factors: np.ndarray) -> PoseGraph:
    """`graph` with each edge's whitened axis a divided by factors[a] (its σ along a multiplied by it)."""
    D = np.diag(1.0 / np.asarray(factors, dtype=np.float64))
    return replace(
        graph,
        edges=tuple(
            replace(e, noise=gtsam.noiseModel.Gaussian.SqrtInformation(D @ np.asarray(e.noise.R())))
            for e in graph.edges
        ),
    )


def axis_factors(graph: PoseGraph, values: gtsam.Values, seed: int = 0) -> np.ndarray:
    """The per-axis factors (d,) that make each whitened axis's Σ r² equal its redundancy at the optimum.

    `values` should be near the optimum of the graph's inliers (the scale's robust fit); each pass leaves
    out the closures beyond KEEP under the noise so far, so planted wrong closures do not count, and the
    passes end when the factors and the closures kept have both settled.
    """
    dim = graph.dim
    factors = np.ones(dim)
    rng = np.random.default_rng(seed)
    limit = chi2.ppf(KEEP, dim)
    for _ in range(PASSES):
        scaled = axis_scaled(graph, factors)
        kept = tuple(e for e in scaled.edges if e.kind != LOOP_CLOSURE or 2.0 * e.factor().error(values) <= limit)
        inliers = replace(scaled, initial=values, edges=kept)
        values = optimised(inliers)
        step = _components(inliers, values, rng)
        factors = factors * step
        if np.abs(step - 1.0).max() <= TOLERANCE:
            break
    return factors


def _components(graph: PoseGraph, values: gtsam.Values, rng: np.random.Generator) -> np.ndarray:
    """One variance-component step per axis at `values`: √(Σ r² / Σ (1 − h_ii)) over the axis's rows."""
    dim = graph.dim
    rows, cols, entries = anchored(graph, values).linearize(values).sparseJacobian_()
    rows, cols = rows.astype(np.int64) - 1, cols.astype(np.int64) - 1
    width = int(cols.max())  # the last column is b
    is_b = cols == width
    m = len(graph.edges) * dim  # the edges' rows; the prior's (`anchored`) follow
    A = coo_matrix((entries[~is_b], (rows[~is_b], cols[~is_b])), shape=(m + dim, width)).tocsr()
    b = np.zeros(m + dim)
    b[rows[is_b]] = entries[is_b]
    solve = splu((A.T @ A).tocsc()).solve
    Z = rng.choice((-1.0, 1.0), size=(m + dim, PROBES))
    HZ = A @ solve(np.asarray(A.T @ Z))
    leverage = ((Z * HZ).mean(axis=1))[:m].reshape(-1, dim).sum(axis=0)
    squares = (b[:m] ** 2).reshape(-1, dim).sum(axis=0)
    redundancy = np.maximum(len(graph.edges) - leverage, 1.0)
    return np.sqrt(squares / redundancy)
