"""Python constraints as GTSAM factors: a pure residual function becomes a checked `CustomFactor`.

A residual function takes the variables' values (numpy arrays or gtsam objects) and returns
`(error, [J_1, ..., J_n])`, the Jacobians with respect to each variable's tangent space in
GTSAM's convention (Pose3: [ω, v], right perturbation). The wrapper checks every shape on
every call and raises `JacobianShapeError` naming the factor, instead of the garbled error
GTSAM gives for a wrong-shaped Jacobian.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gtsam
import numpy as np

from gtsam_fnlp.errors import JacobianShapeError

Residual = Callable[..., tuple[np.ndarray, Sequence[np.ndarray]]]
Reader = Callable[[gtsam.Values, int], Any]
Result = tuple[np.ndarray, Sequence[np.ndarray]]


class Kernel(Protocol):
    """Evaluates many terms of one kind at once, each exactly as its own `residual` would.

    A `TermBatch` hands a kernel all its terms that name it, with each term's values, so that work
    they share (a robot's kinematics, a broad phase over many collision pairs) is done once. None
    stands for a term whose error and Jacobians are all zero (an inactive hinge).
    """

    def __call__(self, terms: Sequence[Term], args: Sequence[Sequence[Any]]) -> list[Result | None]: ...


def read_pose3(values: gtsam.Values, key: int) -> gtsam.Pose3:
    return values.atPose3(key)


def read_vector(values: gtsam.Values, key: int) -> np.ndarray:
    return values.atVector(key)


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


def _shapes(arrays: Sequence[Any]) -> tuple[tuple[int, ...], ...]:
    """`np.shape` of each array, read straight off `.shape` when every one has it (the hot path)."""
    try:
        return tuple([a.shape for a in arrays])
    except AttributeError:
        return tuple(map(np.shape, arrays))


def read_values(readers: Sequence[Reader], keys: Sequence[int], values: gtsam.Values) -> list[Any]:
    """Each key's value, read with its reader."""
    return [read(values, k) for read, k in zip(readers, keys)]


def stamp(args: Sequence[Any]) -> bytes:
    """The exact bytes of a list of variable values (numpy vectors, or gtsam manifold objects by their
    `matrix()`): the key of a one-evaluation memo, built in one pass without a call per value."""
    return b"".join([a.tobytes() if isinstance(a, np.ndarray) else np.asarray(a.matrix()).tobytes() for a in args])


@dataclass(frozen=True, eq=False)
class Term:
    """A Python constraint before GTSAM wraps it: the keys it reads, how to read them, its math, its noise.

    `factor()` makes it one checked `CustomFactor`; `gtsam_fnlp.batch.TermBatch` stacks several
    terms into one factor, so that a solve pays one Python callback for all of them.
    """

    name: str
    keys: tuple[int, ...]
    readers: tuple[Reader, ...]
    dims: tuple[int, ...]
    residual: Residual
    noise: gtsam.noiseModel.Base
    kernel: Kernel | None = None  # evaluates this term with others of its kind inside a batch

    def __post_init__(self) -> None:
        if not (len(self.keys) == len(self.readers) == len(self.dims)):
            raise JacobianShapeError(
                f"{self.name}: {len(self.keys)} keys, {len(self.readers)} readers, {len(self.dims)} dims"
            )
        object.__setattr__(self, "keys", tuple(int(k) for k in self.keys))
        object.__setattr__(self, "dims", tuple(int(d) for d in self.dims))
        rows = self.noise.dim()
        object.__setattr__(self, "_expected", ((rows,), tuple((rows, d) for d in self.dims)))

    @property
    def rows(self) -> int:
        return self.noise.dim()

    def evaluate(self, *args: Any) -> Result:
        """`residual(*args)`, its shapes checked: raises `JacobianShapeError` naming the term."""
        return self.checked(self.residual(*args))

    def checked(self, result: Result) -> Result:
        """`result` as this term's (error, Jacobians), or `JacobianShapeError` naming the term."""
        error, jacobians = result
        error = np.asarray(error, dtype=np.float64)
        expected_error, expected_jacobians = self._expected  # type: ignore[attr-defined]
        # The hot path: one tuple comparison; the full diagnosis only on a mismatch.
        if error.shape != expected_error or _shapes(jacobians) != expected_jacobians:
            check_residual(self.name, error, jacobians, self.dims)
            raise JacobianShapeError(f"{self.name}: error has {error.shape[0]} rows, noise model has {self.rows}")
        return error, jacobians

    def factor(self) -> gtsam.CustomFactor:
        """This term alone as a `gtsam.CustomFactor`."""
        last: list = [None, None, None]  # the inputs' bytes, error and Jacobians of the latest evaluation

        def error_function(this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None) -> np.ndarray:
            args = read_values(self.readers, self.keys, values)
            # LM evaluates the error at a trial point, then linearizes at the same point once the
            # step is accepted: the residual returns both, so the second call is served from memory.
            key = stamp(args)
            if key == last[0]:
                error, jacobians = last[1], last[2]
            else:
                error, jacobians = self.evaluate(*args)
                last[:] = key, error, jacobians
            if H is not None:
                for i, J in enumerate(jacobians):
                    H[i] = np.asarray(J, dtype=np.float64)
            return error

        return gtsam.CustomFactor(self.noise, list(self.keys), error_function)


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
    return Term(name, tuple(keys), tuple(readers), tuple(dims), residual, noise).factor()


def numerical_jacobians(residual: Residual, args: Sequence[Any], eps: float = 1e-6) -> list[np.ndarray]:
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
