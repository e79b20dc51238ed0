"""A cycle's consistency to first order, in closed form: the loop's composed error against its propagated covariance.

Along a simple cycle of relative-pose measurements z_1 … z_m (each traversed forwards or inverted) the
poses can absorb every error but one: the composition P = z_1 ∘ … ∘ z_m, which is the identity for
noiseless measurements. To first order about the measurements, the least-squares optimum of the cycle
is χ² = eᵀ S⁻¹ e with e = Log(P) and S = J_log Σ_P J_logᵀ, Σ_P = Σ_k Ad(s_k⁻¹) Σ_k Ad(s_k⁻¹)ᵀ, s_k the
part of the loop after z_k: the minimum of Σ‖δ_k‖²_{Σ_k} subject to the loop closing. That is the
quantity the chi-square criterion tests after LM (2·error at the optimum), at no solve: a few
compositions per edge instead of an LM run over the cycle's subgraph. It differs from LM's optimum by
terms of second order in the measurements' errors, so the detector trusts it only where it is clearly
below the test's threshold and leaves every other cycle to the oracle (`slam_demo.detect`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import gtsam
import numpy as np

from slam_demo.io import Edge


def covariance(noise: gtsam.noiseModel.Base) -> np.ndarray:
    """The covariance of a Gaussian noise model: (RᵀR)⁻¹ of its square-root information R."""
    R = np.asarray(noise.R(), dtype=np.float64)
    return np.linalg.inv(R.T @ R)


@dataclass(frozen=True)
class Leg:
    """One measurement of a cycle: the edge (and its index), whether it is walked from i to j, its covariance."""

    index: int
    edge: Edge
    forward: bool
    sigma: np.ndarray

    @cached_property
    def traversed(self) -> tuple[gtsam.Pose2 | gtsam.Pose3, np.ndarray]:
        """The measurement as the cycle walks it and its covariance: z⁻¹ backwards, whose right
        perturbation is δ' = −Ad(z) δ."""
        z = self.edge.measured
        if self.forward:
            return z, self.sigma
        adjoint = z.AdjointMap()
        return z.inverse(), adjoint @ self.sigma @ adjoint.T


def loop_chi2(legs: Sequence[Leg]) -> float:
    """First-order χ² of the cycle the legs form, in order (see the module docstring)."""
    first = legs[0].edge.measured
    dim = 6 if isinstance(first, gtsam.Pose3) else 3
    pose = type(first)()
    cov = np.zeros((dim, dim))
    H1, H2 = np.zeros((dim, dim), order="F"), np.zeros((dim, dim), order="F")
    for leg in legs:
        z, sigma = leg.traversed
        pose = pose.compose(z, H1, H2)  # H1 = Ad(z⁻¹), H2 = I
        cov = H1 @ cov @ H1.T + sigma
    J = np.zeros((dim, dim), order="F")
    error = np.asarray(type(pose).Logmap(pose, J))
    S = J @ cov @ J.T
    return float(error @ np.linalg.solve(S, error))


def loop_corrections(legs: Sequence[Leg]) -> tuple[float, list[np.ndarray]]:
    """The first-order χ² and each walked measurement's correction δ_k (z_k ∘ Exp(δ_k)) that closes the loop
    at least cost: δ_k = −Σ_k A_kᵀ S⁻¹ e, A_k = J_log Ad(s_k⁻¹) the loop error's sensitivity to z_k."""
    walked = [leg.traversed for leg in legs]
    suffix = type(walked[0][0])()
    adjoints: list[np.ndarray] = []
    for z, _ in reversed(walked):  # Ad(s_k⁻¹), s_k the part of the loop after z_k
        adjoints.append(suffix.inverse().AdjointMap())
        suffix = z.compose(suffix)
    adjoints.reverse()
    dim = adjoints[0].shape[0]
    J = np.zeros((dim, dim), order="F")
    error = np.asarray(type(suffix).Logmap(suffix, J))
    A = [J @ adjoint for adjoint in adjoints]
    S = sum(a @ sigma @ a.T for a, (_, sigma) in zip(A, walked))
    y = np.linalg.solve(S, error)
    return float(error @ y), [-(sigma @ a.T @ y) for a, (_, sigma) in zip(A, walked)]


def converged_chi2(factors: gtsam.NonlinearFactorGraph, start: gtsam.Values, tolerance: float = 1e-10) -> float:
    """2·error of `factors` at a tightly converged LM optimum from `start`: what `loop_chi2` approximates.

    The oracle's LM stops as soon as a cycle passes, so its error is only a bound; this is the reference.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(200)
    params.setRelativeErrorTol(tolerance)
    params.setAbsoluteErrorTol(0.0)
    return 2.0 * factors.error(gtsam.LevenbergMarquardtOptimizer(factors, start, params).optimize())
