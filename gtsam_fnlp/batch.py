"""Many Python terms as one GTSAM factor: one callback per evaluation instead of one per constraint.

A solve of G[X'] on a graph of Python `CustomFactor`s pays GTSAM's callback overhead (argument
conversion, the GIL, one small Jacobian per key) once per factor per evaluation. A `TermBatch`
stacks the rows of several `Term`s into one factor over the union of their keys: each key is read
once, the terms are evaluated in order and their rows placed one under the other (`evaluate`: the
terms' own unwhitened residuals and Jacobians, stacked).

What the batch hands GTSAM is smaller. Most rows of a manipulation keyframe are inactive hinges
(zero residual, zero Jacobian), and GTSAM's elimination pays for every row of a dense factor. So a
batch with more rows than its tangent width n + 1 hands over at most n + 1 rows: the active
whitened rows as they are when they fit, else their QR factor R with Qᵀe and one row holding the
norm of the rest of e. Either way JᵀJ, Jᵀe and ‖e‖², all that LM reads of a factor, are the
stacked terms' own (to rounding), so LM solves the same problem.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable, Sequence
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp.errors import JacobianShapeError, MalformedGraphError
from gtsam_fnlp.factors import Kernel, Reader, Result, Term, read_values, stamp


def diagonal_sigmas(term: Term) -> np.ndarray:
    """A term's per-row sigmas; a batch stacks only diagonal noise models (isotropic included)."""
    if not isinstance(term.noise, gtsam.noiseModel.Diagonal):
        raise MalformedGraphError(f"{term.name}: a batch stacks diagonal noise models, not {type(term.noise).__name__}")
    return np.asarray(term.noise.sigmas(), dtype=np.float64)


class TermBatch:
    """The terms of a set, evaluated together: their rows stacked, one Jacobian block per key."""

    def __init__(self, terms: Sequence[Term]) -> None:
        if not terms:
            raise JacobianShapeError("a batch needs at least one term")
        self.terms = tuple(terms)
        columns: dict[int, tuple[Reader, int]] = {}
        for term in self.terms:
            for key, read, dim in zip(term.keys, term.readers, term.dims):
                if columns.setdefault(key, (read, dim))[1] != dim:
                    raise JacobianShapeError(
                        f"{term.name}: key {key} has dimension {dim} here, {columns[key][1]} elsewhere"
                    )
        self.keys = tuple(columns)
        self._readers = tuple(read for read, _ in columns.values())
        self.dims = tuple(dim for _, dim in columns.values())
        position = {key: i for i, key in enumerate(self.keys)}
        self._slots = tuple(tuple(position[k] for k in term.keys) for term in self.terms)
        kernels: dict[int, tuple[Kernel, list[int]]] = {}
        for i, term in enumerate(self.terms):
            if term.kernel is not None:
                kernels.setdefault(id(term.kernel), (term.kernel, []))[1].append(i)
        self._kernels = tuple((kernel, tuple(members)) for kernel, members in kernels.values())
        self._alone = tuple(i for i, term in enumerate(self.terms) if term.kernel is None)
        ends = np.cumsum([term.rows for term in self.terms])
        self.spans = tuple(zip((0, *ends[:-1].tolist()), ends.tolist()))  # each term's rows
        self.rows = int(ends[-1])
        sigmas = np.concatenate([diagonal_sigmas(t) for t in self.terms])
        self._whiten = 1.0 / sigmas
        self.width = int(sum(self.dims))
        self._columns = np.cumsum((0, *self.dims)).tolist()
        c = self._columns
        self._cells = tuple(  # each term's rows and, per variable, its block of the stacked Jacobian
            (slice(a, b), tuple((slice(a, b), slice(c[s], c[s + 1])) for s in slots))
            for (a, b), slots in zip(self.spans, self._slots)
        )
        # A factor of more rows than width + 1 is packed to width + 1 rows of unit noise.
        self.packed = self.rows > self.width + 1
        self.noise = (
            gtsam.noiseModel.Unit.Create(self.width + 1) if self.packed else gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        )
        self._last: tuple[bytes | None, Any, Any] = (None, None, None)  # stamp, error, stacked Jacobian
        self._last_packed: tuple[Any, Any, Any] = (None, None, None)

    def evaluate(self, values: gtsam.Values) -> tuple[np.ndarray, list[np.ndarray]]:
        """The stacked unwhitened error (rows,) and each key's Jacobian (rows, dim), memoised on the values."""
        error, stacked = self.stacked(values)
        return error, self._per_key(stacked)

    def _per_key(self, matrix: np.ndarray) -> list[np.ndarray]:
        """A matrix over the stacked columns, split into each key's block (views)."""
        c = self._columns
        return [matrix[:, c[i] : c[i + 1]] for i in range(len(self.dims))]

    def stacked(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
        """The stacked unwhitened error (rows,) and Jacobian (rows, width), keys' columns in `keys` order."""
        args = read_values(self._readers, self.keys, values)
        key = stamp(args)
        if key == self._last[0]:
            return self._last[1], self._last[2]
        error = np.zeros(self.rows)
        jacobian = np.zeros((self.rows, self.width))
        terms, slots = self.terms, self._slots
        alone = ((i, terms[i].residual(*[args[s] for s in slots[i]])) for i in self._alone)  # lazy: checked in turn
        self._place(error, jacobian, alone)
        for kernel, members in self._kernels:
            results = kernel([terms[i] for i in members], [[args[s] for s in slots[i]] for i in members])
            self._place(error, jacobian, zip(members, results))
        self._last = (key, error, jacobian)
        return error, jacobian

    def _place(self, error: np.ndarray, jacobian: np.ndarray, results: Iterable[tuple[int, Result | None]]) -> None:
        """Each term's checked rows into the stacked error and Jacobian; None leaves its rows zero, as they are."""
        terms, cells = self.terms, self._cells
        for i, result in results:
            if result is not None:
                e, Js = terms[i].checked(result)
                rows, blocks = cells[i]
                error[rows] = e
                for block, J in zip(blocks, Js):
                    jacobian[block] = J

    def errors(self, values: gtsam.Values) -> list[np.ndarray]:
        """Each term's unwhitened error at `values`, in the batch's order."""
        error, _ = self.stacked(values)
        return [error[a:b] for a, b in self.spans]

    def pack(self, values: gtsam.Values) -> tuple[np.ndarray, list[np.ndarray]]:
        """The width + 1 whitened rows with the stacked terms' JᵀJ, Jᵀe and ‖e‖² (see the module's doc)."""
        error, stacked = self.stacked(values)
        if self._last_packed[0] is error:
            return self._last_packed[1], self._last_packed[2]
        e = error * self._whiten
        J = stacked * self._whiten[:, None]
        active = np.flatnonzero((e != 0.0) | J.any(axis=1))
        out_e, out_J = np.zeros(self.width + 1), np.zeros((self.width + 1, self.width))
        if len(active) <= self.width + 1:
            out_e[: len(active)], out_J[: len(active)] = e[active], J[active]
        else:
            Q, R = np.linalg.qr(J[active])
            along = Q.T @ e[active]
            out_e[: self.width], out_J[: self.width] = along, R
            out_e[self.width] = np.linalg.norm(e[active] - Q @ along)
        packed = (out_e, self._per_key(out_J))
        self._last_packed = (error, *packed)
        return packed

    def norm(self, values: gtsam.Values) -> np.ndarray:
        """A (width + 1,) vector whose norm is the stacked whitened error's: all GTSAM reads of a packed
        factor's error when it asks for no Jacobians (LM's trial points)."""
        error, _ = self.stacked(values)
        out = np.zeros(self.width + 1)
        out[0] = np.linalg.norm(error * self._whiten)
        return out

    def factor(self) -> gtsam.CustomFactor:
        """The batch as one `gtsam.CustomFactor` (packed when it has more rows than width + 1)."""
        if not self.packed:

            def error_function(
                this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None
            ) -> np.ndarray:
                error, jacobians = self.evaluate(values)
                if H is not None:
                    for i, J in enumerate(jacobians):
                        H[i] = J
                return error

        else:

            def error_function(
                this: gtsam.CustomFactor, values: gtsam.Values, H: list[np.ndarray] | None
            ) -> np.ndarray:
                if H is None:
                    return self.norm(values)
                error, jacobians = self.pack(values)
                for i, J in enumerate(jacobians):
                    H[i] = J
                return error

        return gtsam.CustomFactor(self.noise, list(self.keys), error_function)


class BatchCache:
    """The batches of recently solved sets, so that restarts and repeated solves reuse them (LRU)."""

    def __init__(self, size: int = 4096) -> None:
        self.size = size
        self._batches: OrderedDict[tuple[int, ...], tuple[TermBatch, gtsam.CustomFactor]] = OrderedDict()

    def get(self, members: tuple[int, ...], terms: Sequence[Term]) -> tuple[TermBatch, gtsam.CustomFactor]:
        """The batch of `terms` (the constraints `members`) and its factor, made on first use."""
        found = self._batches.get(members)
        if found is None:
            batch = TermBatch(terms)
            found = self._batches[members] = (batch, batch.factor())
            if len(self._batches) > self.size:
                self._batches.popitem(last=False)
        else:
            self._batches.move_to_end(members)
        return found
