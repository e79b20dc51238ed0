"""Python constraints as GTSAM factors: a pure residual function becomes a checked `CustomFactor`.

A residual function takes the variables' values (numpy arrays or gtsam objects) and returns
`(error, [J_1, ..., J_n])`, the Jacobians with respect to each variable's tangent space in
GTSAM's convention (Pose3: [ω, v], right perturbation). The wrapper checks every shape on
every call and raises `JacobianShapeError` naming the factor, instead of the garbled error
GTSAM gives for a wrong-shaped Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp.errors import JacobianShapeError

Residual = Callable[..., tuple[np.ndarray, Sequence[np.ndarray]]]
Reader = Callable[[gtsam.Values, int], Any]


def read_pose3(values: gtsam.Values, key: int) -> gtsam.Pose3:
    return values.atPose3(key)


def read_vector(values: gtsam.Values, key: int) -> np.ndarray:
    return values.atVector(key)


def _bytes(value: Any) -> bytes:
    """The exact bytes of a variable's value (a numpy vector or a gtsam manifold object)."""
    if isinstance(value, np.ndarray):
        return value.tobytes()
    return np.asarray(value.matrix()).tobytes()


def hinge(g: np.ndarray, jacobians: Sequence[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Residual of the inequality g <= 0: max(g, 0), with zero Jacobian rows where satisfied."""
    g = np.asarray(g, dtype=np.float64)
    active = (g > 0.0).astype(np.float64)
    return g * active, [active[:, None] * J for J in jacobians]


def check_residual(name: str, error: np.ndarray, jacobians: Sequence[np.ndarray], dims: Sequence[int]) -> None:
    """Raise `JacobianShapeError` unless error is (m,) and J_i is (m, dims[i]) for each variable."""
    error = np.asarray(error)
    if error.ndim != 1:
        raise JacobianShapeError(f"{name}: error must be a 1-D vector, got shape {error.shape}")
    if len(jacobians) != len(dims):
        raise JacobianShapeError(f"{name}: {len(jacobians)} Jacobians for {len(dims)} variables")
    for i, (J, d) in enumerate(zip(jacobians, dims)):
        shape = np.shape(J)
        if shape != (error.shape[0], d):
            raise JacobianShapeError(f"{name}: Jacobian {i} has shape {shape}, expected {(error.shape[0], d)}")


def custom_factor(
    name: str,
    keys: Sequence[int],
    readers: Sequence[Reader],
    dims: Sequence[int],
    residual: Residual,
    noise: gtsam.noiseModel.Base,
) -> gtsam.CustomFactor:
    """A `gtsam.CustomFactor` over `keys` evaluating `residual(*values)` with shape checks.

    `readers[i]` reads variable i from `gtsam.Values`; `dims[i]` is its tangent dimension.
    """
    if not (len(keys) == len(readers) == len(dims)):
        raise JacobianShapeError(f"{name}: {len(keys)} keys, {len(readers)} readers, {len(dims)} dims")
    keys = [int(k) for k in keys]
    rows = noise.dim()
    expected_error = (rows,)
    expected_jacobians = tuple((rows, int(d)) for d in dims)
    last: list = [None, None, None]  # the inputs' bytes, error and Jacobians of the latest evaluation

    def error_function(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
        args = [read(values, k) for read, k in zip(readers, keys)]
        # LM evaluates the error at a trial point, then linearizes at the same point once the
        # step is accepted: the residual returns both, so the second call is served from memory.
        stamp = b"".join(_bytes(a) for a in args)
        if stamp == last[0]:
            error, jacobians = last[1], last[2]
        else:
            error, jacobians = residual(*args)
            error = np.asarray(error, dtype=np.float64)
            # The hot path: one tuple comparison per Jacobian; the full diagnosis only on a mismatch.
            if error.shape != expected_error or any(
                np.shape(J) != shape for J, shape in zip(jacobians, expected_jacobians)
            ) or len(jacobians) != len(dims):
                check_residual(name, error, jacobians, dims)
                raise JacobianShapeError(f"{name}: error has {error.shape[0]} rows, noise model has {rows}")
            last[:] = stamp, error, jacobians
        if H is not None:
            for i, J in enumerate(jacobians):
                H[i] = np.asarray(J, dtype=np.float64)
        return error

    return gtsam.CustomFactor(noise, keys, error_function)


def numerical_jacobians(
    residual: Residual, args: Sequence[Any], eps: float = 1e-6
) -> list[np.ndarray]:
    """Central-difference Jacobians of `residual` w.r.t. each argument's tangent space.

    Vectors are perturbed additively, gtsam manifold objects with `retract` (their own
    tangent convention), so the result is comparable with analytic GTSAM-convention Jacobians.
    """
    out = []
    for i, arg in enumerate(args):
        dim = arg.shape[0] if isinstance(arg, np.ndarray) else len(arg.localCoordinates(arg))
        cols = []
        for j in range(dim):
            step = np.zeros(dim)
            step[j] = eps
            plus, minus = list(args), list(args)
            if isinstance(arg, np.ndarray):
                plus[i], minus[i] = arg + step, arg - step
            else:
                plus[i], minus[i] = arg.retract(step), arg.retract(-step)
            cols.append((np.asarray(residual(*plus)[0]) - np.asarray(residual(*minus)[0])) / (2 * eps))
        out.append(np.stack(cols, axis=1))
    return out
