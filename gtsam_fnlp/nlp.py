"""The Factored-NLP: typed variables and constraints over a `gtsam.NonlinearFactorGraph`.

A `FactoredNLP` is the bipartite graph of paper §III-A. It owns the GTSAM graph and the
initial values, names every variable and constraint with a *kind* (what the GNN keys its
message networks on), and answers structural questions (variable-induced subgraphs,
connected components) without solving anything. Solving lives in `solver.py`.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np

from gtsam_fnlp.batch import BatchCache, TermBatch
from gtsam_fnlp.checks import POSITIVE, check
from gtsam_fnlp.components import components
from gtsam_fnlp.errors import FnlpError, JacobianShapeError, MalformedGraphError
from gtsam_fnlp.factors import Term, check_residual
from gtsam_fnlp.values import non_finite_keys, value_type_name

if TYPE_CHECKING:
    from gtsam_fnlp.solver import SolverConfig, SolveResult


@dataclass(frozen=True)
class Variable:
    """One variable node: a gtsam key with a kind, a feature vector z⁰ and a readable name."""

    key: int
    kind: str
    features: np.ndarray
    name: str
    meta: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Constraint:
    """One constraint node: factor `index` in the graph, its kind and the ordered keys it reads."""

    index: int
    kind: str
    keys: tuple[int, ...]
    name: str
    tolerance: float | None = None  # None: the solver config's residual tolerance
    meta: Mapping[str, Any] = field(default_factory=dict)
    # Constraints of one batch whose Python terms a solve holds together are evaluated in one callback
    # (`FactoredNLP.subgraph`); None: its own factor.
    batch: Hashable | None = None

    @property
    def is_unary(self) -> bool:
        return len(self.keys) == 1


def _check_custom_factor(name: str, factor: gtsam.CustomFactor, values: gtsam.Values, dims: list[int]) -> None:
    """Evaluate a Python factor once and check its error's and Jacobians' shapes, without `linearize`.

    `linearize` copies the Jacobians into blocks sized by the keys' dimensions in C++, so a wrong shape
    from a raw `gtsam.CustomFactor` corrupts memory (a segmentation fault). `unwhitenedError` given
    Jacobians to fill hands them back to Python instead, where they are checked.
    """
    jacobians = gtsam.JacobianVector([np.zeros((0, 0)) for _ in dims])
    try:
        error = np.asarray(factor.unwhitenedError(values, jacobians))
    except FnlpError:
        raise
    except Exception as err:  # the user's callback, or gtsam casting what it returned
        raise MalformedGraphError(f"{name}: its error function failed: {type(err).__name__}: {err}") from err
    check_residual(name, error, list(jacobians), dims)
    if error.shape[0] != factor.dim():
        raise JacobianShapeError(f"{name}: error has {error.shape[0]} rows, its noise model {factor.dim()}")


class FactoredNLP:
    """A feasibility problem: find values satisfying every constraint of a factor graph."""

    def __init__(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        variables: Sequence[Variable],
        constraints: Sequence[Constraint],
        config: SolverConfig | None = None,
        meta: Mapping[str, Any] | None = None,
        terms: Mapping[int, Term] | None = None,
    ) -> None:
        """`terms[i]`, where given, is the Python math of factor i (a `Term` whose `factor()` it is):
        solves then stack the terms of one `Constraint.batch` into one factor."""
        from gtsam_fnlp.solver import SolverConfig

        self.graph = graph
        self.values = values
        self.variables: dict[int, Variable] = {v.key: v for v in variables}
        self._keys = tuple(self.variables)
        self.constraints: list[Constraint] = list(constraints)
        self.config = config if config is not None else SolverConfig()
        self.meta: dict[str, Any] = dict(meta or {})
        self.terms: dict[int, Term] = dict(terms or {})
        self._batches = BatchCache()
        self._validate()
        self._order = {k: i for i, k in enumerate(self._keys)}
        self.dims: dict[int, int] = {int(k): int(d) for k, d in self.values.dims().items()}
        self._factors = [self.graph.at(i) for i in range(self.graph.size())]  # one wrapper each, not one per `at`
        self.rows: list[int] = [self._factors[c.index].dim() for c in self.constraints]
        self._constraints_of: dict[int, list[int]] = {k: [] for k in self.variables}
        for c in self.constraints:
            for k in c.keys:
                self._constraints_of[k].append(c.index)
        self._owned = self._owners()

    def _owners(self) -> dict[int, list[int]]:
        """Each constraint filed under one of its keys, the one read by the fewest constraints (first on ties).

        A constraint is in G[X'] only if its owner is in X', so `induced_constraints` looks at each
        candidate once, from its owner alone: on a pose graph with closure variables a closure's two
        factors belong to its variable, and a pose owns only its odometry.
        """
        owned: dict[int, list[int]] = {}
        for c in self.constraints:
            if c.keys:
                owner = min(c.keys, key=lambda k: len(self._constraints_of[k]))
                owned.setdefault(owner, []).append(c.index)
        return owned

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_gtsam(
        cls,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        variable_kinds: Mapping[int, str] | None = None,
        constraint_kinds: Mapping[int, str] | Sequence[str] | None = None,
        *,
        variable_features: Mapping[int, np.ndarray] | None = None,
        variable_names: Mapping[int, str] | None = None,
        constraint_names: Mapping[int, str] | None = None,
        config: SolverConfig | None = None,
    ) -> FactoredNLP:
        """Wrap any GTSAM graph. Kinds default to the value's type / the factor's class name."""
        if not isinstance(graph, gtsam.NonlinearFactorGraph):
            raise MalformedGraphError(f"expected a gtsam.NonlinearFactorGraph, got {type(graph).__name__}")
        if not isinstance(values, gtsam.Values):
            raise MalformedGraphError(f"expected gtsam.Values, got {type(values).__name__}")
        if graph.size() == 0:
            raise MalformedGraphError("the factor graph is empty: there is nothing to be feasible or not")
        variable_kinds = dict(variable_kinds or {})
        variable_features = dict(variable_features or {})
        variable_names = dict(variable_names or {})
        constraint_names = dict(constraint_names or {})
        if constraint_kinds is not None and not isinstance(constraint_kinds, Mapping):
            constraint_kinds = dict(enumerate(constraint_kinds))
        constraint_kinds = dict(constraint_kinds or {})

        constraints = []
        for i in range(graph.size()):
            factor = graph.at(i)
            if factor is None:
                raise MalformedGraphError(f"factor slot {i} of the graph is empty")
            keys = tuple(int(k) for k in factor.keys())
            kind = constraint_kinds.get(i, type(factor).__name__)
            constraints.append(Constraint(i, kind, keys, constraint_names.get(i, f"{kind}#{i}")))
        variables = []
        for key in (int(k) for k in values.keys()):
            kind = variable_kinds.get(key) or value_type_name(values, key)
            variables.append(
                Variable(
                    key,
                    kind,
                    np.asarray(variable_features.get(key, np.zeros(0)), dtype=np.float64),
                    variable_names.get(key, gtsam.DefaultKeyFormatter(key)),
                )
            )
        return cls(graph, values, variables, constraints, config=config)

    def _validate(self) -> None:
        if self.graph.size() != len(self.constraints):
            raise MalformedGraphError(
                f"{len(self.constraints)} constraints described for a graph of {self.graph.size()} factors"
            )
        for pos, c in enumerate(self.constraints):
            if c.index != pos:
                raise MalformedGraphError(f"constraint {c.name!r} has index {c.index}, expected {pos}")
            if c.tolerance is not None:  # 0 divides by zero, a negative one switches the constraint off, NaN fails it
                check(
                    f"constraint {c.name!r} (factor {c.index}): tolerance", c.tolerance, POSITIVE, MalformedGraphError
                )
            missing = [k for k in c.keys if k not in self.variables]
            if missing:
                names = ", ".join(gtsam.DefaultKeyFormatter(k) for k in missing)
                raise MalformedGraphError(f"factor {c.index} ({c.kind}) reads key(s) {names} that have no value")
        for index, term in self.terms.items():
            if not 0 <= index < len(self.constraints) or term.keys != self.constraints[index].keys:
                raise MalformedGraphError(f"term {term.name!r} is given for factor {index}, which reads other keys")
        bad = non_finite_keys(self.values)
        if bad:
            names = ", ".join(self.variables[k].name if k in self.variables else str(k) for k in bad)
            raise MalformedGraphError(f"initial values contain NaN or inf at: {names}")
        # A Python factor that raises inside a whole-graph (multithreaded) linearization can take
        # the process down; evaluate each one alone once, so its error surfaces here, clearly.
        dims: dict[int, int] | None = None
        for c in self.constraints:
            factor = self.graph.at(c.index)
            if isinstance(factor, gtsam.CustomFactor):
                dims = dims or {int(k): int(d) for k, d in self.values.dims().items()}
                _check_custom_factor(f"factor {c.index} ({c.name})", factor, self.values, [dims[k] for k in c.keys])

    # ------------------------------------------------------------------ structure
    @property
    def keys(self) -> tuple[int, ...]:
        """All variable keys, in insertion order (the order extractors split on); made once, not per call."""
        return self._keys

    def __len__(self) -> int:
        return len(self.variables)

    def __repr__(self) -> str:
        return f"FactoredNLP({len(self.variables)} variables, {len(self.constraints)} constraints)"

    def factor(self, index: int) -> gtsam.NonlinearFactor:
        """Factor `index` of the graph (held once: gtsam's `at` makes a new wrapper on every call)."""
        return self._factors[index]

    def constraints_of(self, key: int) -> list[int]:
        """Indices of the constraints that read variable `key`."""
        return self._constraints_of[key]

    def neighborhood(self, seeds: Iterable[int], hops: int, within: Iterable[int] | None = None) -> list[int]:
        """The variables at most `hops` constraints away from `seeds` (sorted), walking only inside `within`."""
        inside = set(self.variables if within is None else within)
        reached = {k for k in seeds if k in inside}
        frontier = set(reached)
        for _ in range(hops):
            edges = (self.constraints[ci].keys for v in frontier for ci in self._constraints_of.get(v, ()))
            frontier = {k for keys in edges if inside.issuperset(keys) for k in keys} - reached  # edges of G[within]
            reached |= frontier
        return sorted(reached)

    def induced_constraints(self, variables: Iterable[int] | None = None) -> list[int]:
        """Constraints of G[X']: those whose every variable is in X' (paper §III-A)."""
        if variables is None:
            return [c.index for c in self.constraints]
        chosen = variables if isinstance(variables, (set, frozenset)) else set(variables)
        owned, constraints = self._owned, self.constraints
        out = [ci for k in chosen for ci in owned.get(k, ()) if chosen.issuperset(constraints[ci].keys)]
        out.sort()
        return out

    def connected_components(self, variables: Iterable[int] | None = None) -> list[frozenset[int]]:
        """Connected components of G[X'], each a set of variable keys, ordered by first key."""
        chosen: Sequence[int]
        wanted: set[int] | None = None
        if variables is None:
            chosen = self.keys
        else:
            wanted = set(variables)
            chosen = (
                [k for k in self.keys if k in wanted]
                if len(wanted) * 8 > len(self.keys)
                else sorted(wanted, key=self._order.__getitem__)
            )
        edges = (self.constraints[ci].keys for ci in self.induced_constraints(wanted))
        return [frozenset(g) for g in components(chosen, edges)]

    def describe(self, variables: Iterable[int]) -> str:
        """A short human-readable listing of variables and their induced constraints."""
        wanted = set(variables)
        keys = [k for k in self.keys if k in wanted]
        vs = ", ".join(self.variables[k].name for k in keys)
        cs = ", ".join(self.constraints[i].name for i in self.induced_constraints(keys))
        return f"variables: {vs}\nconstraints: {cs}"

    # ------------------------------------------------------------------ solving
    def _grouped(self, factors: Sequence[int]) -> tuple[list[int], list[tuple[int, ...]]]:
        """The factors a solve keeps as they are, and the members of each batch (in `factors`' order)."""
        single: list[int] = []
        groups: dict[Hashable, list[int]] = {}
        for i in factors:
            batch = self.constraints[i].batch
            if batch is None or i not in self.terms:
                single.append(i)
            else:
                groups.setdefault(batch, []).append(i)
        return single, [tuple(m) for m in groups.values()]

    def _batch(self, members: tuple[int, ...]) -> tuple[TermBatch, gtsam.CustomFactor]:
        """The batch of these constraints' terms and its factor (made once, then reused)."""
        return self._batches.get(members, [self.terms[i] for i in members])

    def subgraph(self, factors: Sequence[int]) -> gtsam.NonlinearFactorGraph:
        """The GTSAM graph of these constraints as a solve runs it: the Python terms of each batch stacked
        into one factor (the same least-squares problem: `gtsam_fnlp.batch`), every other factor as it is."""
        single, groups = self._grouped(factors)
        graph = gtsam.NonlinearFactorGraph()
        for i in single:
            graph.push_back(self._factors[i])
        for members in groups:
            graph.push_back(self._batch(members)[1] if len(members) > 1 else self._factors[members[0]])
        return graph

    def unwhitened_errors(self, factors: Sequence[int], values: gtsam.Values) -> list[np.ndarray]:
        """Each constraint's unwhitened residual at `values`, in `factors`' order (a batch evaluates once)."""
        single, groups = self._grouped(factors)
        # a noise-model factor each (checked when the NLP is built); the stubs say NonlinearFactor
        factor = self._factors
        out: dict[int, np.ndarray] = {i: np.asarray(factor[i].unwhitenedError(values)) for i in single}  # type: ignore[attr-defined]
        for members in groups:
            if len(members) == 1:
                out[members[0]] = np.asarray(factor[members[0]].unwhitenedError(values))  # type: ignore[attr-defined]
            else:
                out.update(zip(members, self._batch(members)[0].errors(values)))
        return [out[i] for i in factors]

    def solve(self, variables: Iterable[int] | None = None, config: SolverConfig | None = None) -> SolveResult:
        """Run the feasibility oracle on G[X'] (None = the whole graph)."""
        from gtsam_fnlp.solver import solve

        return solve(self, variables, config or self.config)

    def is_feasible(self, variables: Iterable[int] | None = None) -> bool:
        """True iff the oracle finds values satisfying every constraint of G[X']."""
        return self.solve(variables).feasible
