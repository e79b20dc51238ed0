"""Your own constraint in Python, in the same graph as GTSAM's factors: `custom_factor`.

`on_circle` keeps a 2-D point at distance r from the origin: a pure residual that returns the
error and its Jacobian. `custom_factor` wraps it as a `gtsam.CustomFactor` that checks the shapes
on every call, so a wrong-shaped Jacobian raises `JacobianShapeError` naming the factor instead of
crashing GTSAM. Point a must be on the unit circle and pinned at (3, 0): a conflict of one
variable; point b only has to be on a circle of radius 2, which it can.

    .venv/bin/python examples/02_custom_factor.py
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP, JacobianShapeError, custom_factor, find_conflicts
from gtsam_fnlp.factors import read_vector

HARD = gtsam.noiseModel.Isotropic.Sigma(1, 1e-3)


def on_circle(radius: float) -> Callable[[np.ndarray], tuple[np.ndarray, list[np.ndarray]]]:
    """The residual |p| - r and its 1x2 Jacobian p / |p|."""

    def residual(p: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        norm = max(float(np.linalg.norm(p)), 1e-12)
        return np.array([norm - radius]), [(p / norm).reshape(1, 2)]

    return residual


def circle_factor(key: int, radius: float) -> gtsam.CustomFactor:
    """Point `key` on the circle of `radius` about the origin, as a GTSAM factor."""
    return custom_factor("OnCircle", [key], [read_vector], [2], on_circle(radius), HARD)


def main() -> None:
    """Find the one-variable conflict, then show what a wrong Jacobian shape gives."""
    a, b = 1, 2
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(circle_factor(a, 1.0))
    graph.add(gtsam.PriorFactorPoint2(a, np.array([3.0, 0.0]), gtsam.noiseModel.Isotropic.Sigma(2, 1e-3)))
    graph.push_back(circle_factor(b, 2.0))
    values = gtsam.Values()
    values.insert(a, np.array([1.0, 1.0]))
    values.insert(b, np.array([1.0, 1.0]))
    kinds = {0: "OnCircle", 2: "OnCircle"}  # factor index -> kind; the others default to the factor's class
    nlp = FactoredNLP.from_gtsam(graph, values, constraint_kinds=kinds, variable_names={a: "a", b: "b"})
    print("feasible:", nlp.is_feasible(), "| b alone:", nlp.is_feasible([b]))
    (conflict,) = find_conflicts(nlp, method="deletion")
    print(
        "conflict:",
        sorted(nlp.variables[k].name for k in conflict.variables),
        sorted(nlp.constraints[i].kind for i in conflict.constraints),
    )

    wrong = custom_factor("Skewed", [a], [read_vector], [2], lambda p: (p[:1], [np.eye(1, 3)]), HARD)
    try:
        wrong.linearize(values)
    except JacobianShapeError as err:
        print("refused:", err)


if __name__ == "__main__":
    main()
