"""GraphRecord: a Factored-NLP's structure, features and conflict labels as plain arrays.

This is what learning reads and what datasets store: no GTSAM object, no domain import.
Variables are numbered 0..N-1 in the NLP's key order; each constraint lists its variables in
its own fixed order (the order its message network concatenates them in). Unary constraints
are kept (their data is already in the features; the GNN skips them as edges).

Label convention (paper §IV-B): y_i = 0 iff variable i is in some minimal infeasible subgraph;
a feasible NLP is labelled all ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gtsam_fnlp.components import diameter
from gtsam_fnlp.nlp import FactoredNLP


@dataclass
class GraphRecord:
    """One labelled Factored-NLP, domain-agnostic."""

    variable_kinds: list[str]
    features: np.ndarray  # (N, F) float
    constraint_kinds: list[str]
    constraint_vars: list[tuple[int, ...]]  # per constraint, ordered variable indices
    conflicts: list[list[int]] = field(default_factory=list)  # each: variable indices of a minimal conflict
    feasible: bool | None = None  # None: not labelled
    meta: dict[str, Any] = field(default_factory=dict)  # domain data (per-variable steps, scene, plan, costs)

    @property
    def num_variables(self) -> int:
        return len(self.variable_kinds)

    @property
    def labels(self) -> np.ndarray:
        """y_i = 0 iff variable i is in some conflict (all ones for a feasible NLP)."""
        y = np.ones(self.num_variables, dtype=np.float32)
        for c in self.conflicts:
            y[list(c)] = 0.0
        return y

    @classmethod
    def from_nlp(
        cls,
        nlp: FactoredNLP,
        conflicts: Sequence[Sequence[int]] | None = None,
        feasible: bool | None = None,
        meta: dict[str, Any] | None = None,
    ) -> GraphRecord:
        """The record of `nlp`; `conflicts` are sets of gtsam keys (as `Conflict.variables`)."""
        index = {k: i for i, k in enumerate(nlp.keys)}
        dims = {v.features.shape[0] for v in nlp.variables.values()}
        width = max(dims) if dims else 0
        features = np.zeros((len(index), width), dtype=np.float32)
        for k, i in index.items():
            z = nlp.variables[k].features
            features[i, : z.shape[0]] = z
        if feasible is None and conflicts is not None:
            feasible = len(conflicts) == 0
        return cls(
            variable_kinds=[nlp.variables[k].kind for k in nlp.keys],
            features=features,
            constraint_kinds=[c.kind for c in nlp.constraints],
            constraint_vars=[tuple(index[k] for k in c.keys) for c in nlp.constraints],
            conflicts=[sorted(index[k] for k in c) for c in (conflicts or [])],
            feasible=feasible,
            meta=dict(meta or {}),
        )

    def induced_constraints(self, variables: Sequence[int]) -> list[int]:
        """Constraints whose every variable is among `variables` (the record's G[X'])."""
        chosen = set(variables)
        return [a for a, vs in enumerate(self.constraint_vars) if all(v in chosen for v in vs)]

    def diameter(self) -> int:
        """Hops across the graph: the largest distance between two variables joined by constraints
        (two share a hop when a constraint of arity >= 2 holds both; `gtsam_fnlp.components.diameter`)."""
        return diameter(range(self.num_variables), [vs for vs in self.constraint_vars if len(vs) >= 2])
