"""Extending gtsam-fnlp: a new constraint kind, a new domain, a new method (docs/extending.md).

1. A constraint kind is a pure residual with analytic Jacobians, checked against numerical ones and
   wrapped as a GTSAM factor by `custom_factor`.
2. A domain turns its own data (a plain dict, the "spec") into a `FactoredNLP` with named, typed
   variables and constraints, and registers a builder so that a saved NLP of Python factors loads.
3. A method is an extractor registered under a name: `find_conflicts(nlp, method=name)` runs it.

    .venv/bin/python examples/05_extending.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp import (
    Constraint,
    FactoredNLP,
    Variable,
    custom_factor,
    find_conflicts,
    load_nlp,
    register_method,
    save_nlp,
)
from gtsam_fnlp.extract import deletion_filter
from gtsam_fnlp.factors import Residual, numerical_jacobians, read_vector
from gtsam_fnlp.io import register_builder
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.registry import reducer_method

HARD = gtsam.noiseModel.Isotropic.Sigma(1, 1e-3)  # a one-row hard constraint


# 1. A constraint kind: two points at least `gap` apart, a hinge that is zero once they are.
def apart(gap: float) -> Residual:
    """Residual max(0, gap - |a - b|) and its Jacobians with respect to a and b."""

    def residual(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        d = a - b
        dist = max(float(np.linalg.norm(d)), 1e-12)
        if dist >= gap:
            return np.zeros(1), [np.zeros((1, 2)), np.zeros((1, 2))]
        u = (d / dist).reshape(1, 2)
        return np.array([gap - dist]), [-u, u]

    return residual


def check_kind() -> float:
    """The largest gap between the analytic and the numerical Jacobians at a point inside the hinge."""
    a, b = np.array([0.1, 0.2]), np.array([0.3, -0.1])
    _, analytic = apart(1.0)(a, b)
    numeric = numerical_jacobians(apart(1.0), [a, b])
    return max(float(np.abs(x - y).max()) for x, y in zip(analytic, numeric))


# 2. A domain: points in a disc, pairs that must keep apart. Its spec is plain JSON data.
def in_disc(radius: float) -> Residual:
    """Residual max(0, |p| - radius) and its Jacobian."""

    def residual(p: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        norm = max(float(np.linalg.norm(p)), 1e-12)
        if norm <= radius:
            return np.zeros(1), [np.zeros((1, 2))]
        return np.array([norm - radius]), [(p / norm).reshape(1, 2)]

    return residual


def build_points(spec: dict[str, Any]) -> FactoredNLP:
    """The NLP of `spec`: {"radius": r, "points": [names], "apart": [[i, j, gap], ...]}."""
    names, radius = spec["points"], float(spec["radius"])
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    variables = [Variable(k, "point", np.array([radius]), name) for k, name in enumerate(names)]
    constraints = []
    for k, name in enumerate(names):
        angle = 2 * np.pi * k / len(names)
        values.insert(k, 0.1 * np.array([np.cos(angle), np.sin(angle)]))  # distinct starts: no zero distances
        graph.push_back(custom_factor("InDisc", [k], [read_vector], [2], in_disc(radius), HARD))
        constraints.append(Constraint(len(constraints), "InDisc", (k,), f"{name} in the disc"))
    for i, j, gap in spec["apart"]:
        graph.push_back(custom_factor("Apart", [i, j], [read_vector, read_vector], [2, 2], apart(gap), HARD))
        constraints.append(Constraint(len(constraints), "Apart", (i, j), f"{names[i]} {gap} from {names[j]}"))
    meta = {"builder": {"name": "points", "spec": spec}}  # what `save` stores instead of Python factors
    return FactoredNLP(graph, values, variables, constraints, meta=meta)


register_builder("points", build_points)  # a package registers it through the entry point gtsam_fnlp.builders


# 3. A method: the deletion filter that drops the most constrained variables first.
def busiest_first(oracle: FeasibilityOracle, candidates: list[int]) -> frozenset[int]:
    """A minimal conflict within `candidates`: the deletion filter, most constraints first."""
    degree = {k: len(oracle.nlp.constraints_of(k)) for k in candidates}
    return deletion_filter(oracle, sorted(candidates, key=lambda k: -degree[k]))


register_method("busiest-first", reducer_method(busiest_first))  # or the entry point gtsam_fnlp.methods


def main() -> None:
    """Check the kind, build and round-trip a domain NLP, and run the new method on it."""
    print(f"Apart's Jacobians: largest gap to numerical {check_kind():.1e}")
    # in a disc of radius 0.6 two points fit 1.1 apart, three pairwise do not (at most 0.6·√3 = 1.04)
    pairs = [[0, 1, 1.1], [1, 2, 1.1], [0, 2, 1.1], [2, 3, 0.3]]
    nlp = build_points({"radius": 0.6, "points": ["p", "q", "r", "s"], "apart": pairs})
    with tempfile.TemporaryDirectory() as tmp:
        save_nlp(nlp, Path(tmp) / "points.json")
        loaded = load_nlp(Path(tmp) / "points.json")
    print("feasible:", loaded.is_feasible())
    for method in ("busiest-first", "quickxplain"):
        for conflict in find_conflicts(loaded, method=method, max_conflicts=2):
            print(
                f"{method}: conflict {sorted(loaded.variables[k].name for k in conflict.variables)},"
                f" {conflict.stats.solves} solves"
            )


if __name__ == "__main__":
    main()
