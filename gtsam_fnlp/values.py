"""Type-agnostic helpers on `gtsam.Values`: type names, NaN checks, random perturbation."""

from __future__ import annotations

from collections.abc import Iterable

import gtsam
import numpy as np

# Typed accessors tried in order to name a value's manifold type (gtsam has no generic `at`).
_TYPED_ACCESSORS: tuple[tuple[str, str], ...] = (
    ("Pose3", "atPose3"),
    ("Pose2", "atPose2"),
    ("Rot3", "atRot3"),
    ("Rot2", "atRot2"),
    ("Unit3", "atUnit3"),
    ("Similarity3", "atSimilarity3"),
    ("NavState", "atNavState"),
)


def value_type_name(values: gtsam.Values, key: int) -> str:
    """Name of the manifold type stored at `key`: 'Pose3', 'Pose2', ..., or 'Vector<n>'."""
    for name, accessor in _TYPED_ACCESSORS:
        try:
            getattr(values, accessor)(key)
        except RuntimeError:
            continue
        return name
    return f"Vector{values.dims()[key]}"


def non_finite_keys(values: gtsam.Values) -> list[int]:
    """Keys whose value contains NaN or inf (detected through the tangent space, for any type)."""
    zero = values.localCoordinates(values)
    return [int(k) for k in values.keys() if not np.all(np.isfinite(zero.at(k)))]


def perturbed(values: gtsam.Values, keys: Iterable[int], scale: float, rng: np.random.Generator) -> gtsam.Values:
    """`values` retracted along a Gaussian tangent step of std `scale` on each of `keys`."""
    dims = values.dims()
    delta = gtsam.VectorValues()
    for key in keys:
        delta.insert(key, rng.normal(0.0, scale, size=int(dims[key])))
    return values.retract(delta)
