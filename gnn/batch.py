"""Many GraphRecords as one disjoint graph: stacked variable features and per-kind index tensors.

Variables of all records are stacked (record r's variable i is row offset[r] + i). Every
constraint of arity ≥ 2 becomes one row of its edge type's (E, arity) index tensor, its
variables in the constraint's own order; unary constraints are not message edges (their
data is already in z⁰). An edge type is a (constraint kind, arity) pair: the `Vocabulary`
maps each to one message network and travels with the model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gnn.errors import ModelMismatchError
from gtsam_fnlp.records import GraphRecord

EdgeType = tuple[str, int]  # (constraint kind, arity)


def _describe(record: GraphRecord, r: int) -> str:
    name = record.meta.get("name") or record.meta.get("id")
    return f"record {r}" + (f" ({name})" if name is not None else "")


@dataclass(frozen=True)
class Vocabulary:
    """The edge types a model has message networks for, and the feature width it reads."""

    edge_types: tuple[EdgeType, ...]
    feature_dim: int

    @classmethod
    def from_records(cls, records: Sequence[GraphRecord]) -> Vocabulary:
        """Every (kind, arity ≥ 2) in `records`, sorted; all records must share one feature width."""
        if not records:
            raise ModelMismatchError("no records to build a vocabulary from")
        widths = {int(r.features.shape[1]) for r in records}
        if len(widths) != 1:
            raise ModelMismatchError(f"records have different feature widths {sorted(widths)}; expected one")
        types = {(k, len(vs)) for r in records for k, vs in zip(r.constraint_kinds, r.constraint_vars) if len(vs) >= 2}
        return cls(tuple(sorted(types)), widths.pop())

    def index(self) -> dict[EdgeType, int]:
        return {t: i for i, t in enumerate(self.edge_types)}

    def check(self, records: Sequence[GraphRecord], edges: bool = True) -> None:
        """Raise `ModelMismatchError` naming the first record with another width or (if `edges`) an unknown edge type."""
        known = set(self.edge_types)
        for r, rec in enumerate(records):
            width = rec.features.shape[1] if rec.features.ndim == 2 else None
            if width != self.feature_dim:
                raise ModelMismatchError(
                    f"{_describe(rec, r)} has feature width {width}; the model reads width {self.feature_dim}"
                )
            for kind, vs in zip(rec.constraint_kinds, rec.constraint_vars) if edges else ():
                if len(vs) >= 2 and (kind, len(vs)) not in known:
                    names = ", ".join(f"{k}/{a}" for k, a in self.edge_types)
                    raise ModelMismatchError(
                        f"{_describe(rec, r)} has constraint kind {kind!r} of arity {len(vs)}, which the model "
                        f"has no message network for (known kind/arity: {names})"
                    )

    def to_dict(self) -> dict[str, Any]:
        return {"edge_types": [[k, a] for k, a in self.edge_types], "feature_dim": self.feature_dim}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> Vocabulary:
        try:
            return cls(tuple((str(k), int(a)) for k, a in doc["edge_types"]), int(doc["feature_dim"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelMismatchError(f"malformed vocabulary in checkpoint: {err}") from err


@dataclass
class Batch:
    """Disjoint union of records: x (N, F), edges[type] (E, arity), y (N,), graph id (N,)."""

    x: torch.Tensor
    edges: list[torch.Tensor]
    y: torch.Tensor
    graph: torch.Tensor
    sizes: list[int]
    extra: dict[str, torch.Tensor] = field(default_factory=dict)  # what a baseline adds (t, e, A, C)

    @property
    def num_graphs(self) -> int:
        return len(self.sizes)

    def to(self, device: torch.device | str) -> Batch:
        """The same batch on `device`."""
        move = lambda t: t.to(device)  # noqa: E731
        return Batch(
            move(self.x),
            [move(e) for e in self.edges],
            move(self.y),
            move(self.graph),
            self.sizes,
            {k: move(v) for k, v in self.extra.items()},
        )

    def split(self, values: torch.Tensor) -> list[np.ndarray]:
        """Per-variable `values` (N,) back into one array per record."""
        return [v.detach().cpu().numpy() for v in torch.split(values, self.sizes)]


def graph_diameters(records: Sequence[GraphRecord]) -> torch.Tensor:
    """Each record's diameter (`GraphRecord.diameter`), the per-graph input of a GNN that scales its K."""
    return torch.tensor([r.diameter() for r in records], dtype=torch.long)


def collate(records: Sequence[GraphRecord], vocab: Vocabulary, edges: bool = True, diameters: bool = False) -> Batch:
    """Stack `records` into one Batch (without edges for models that ignore the graph; with each graph's
    diameter in `extra["diameter"]` for models that scale K with it).

    Raises `ModelMismatchError` on data the vocabulary lacks.
    """
    vocab.check(records, edges)
    index = vocab.index()
    rows: list[list[tuple[int, ...]]] = [[] for _ in vocab.edge_types]
    offset = 0
    for rec in records if edges else ():
        for kind, vs in zip(rec.constraint_kinds, rec.constraint_vars):
            if len(vs) >= 2:
                rows[index[(kind, len(vs))]].append(tuple(offset + v for v in vs))
        offset += rec.num_variables
    index_tensors = [
        torch.tensor(r, dtype=torch.long) if r else torch.zeros((0, arity), dtype=torch.long)
        for r, (_, arity) in zip(rows, vocab.edge_types)
    ]
    sizes = [rec.num_variables for rec in records]
    x = (
        np.concatenate([rec.features for rec in records]).astype(np.float32)
        if records
        else np.zeros((0, vocab.feature_dim))
    )
    y = np.concatenate([rec.labels for rec in records]) if records else np.zeros(0)
    return Batch(
        x=torch.as_tensor(x, dtype=torch.float32),
        edges=index_tensors,
        y=torch.as_tensor(y, dtype=torch.float32),
        graph=torch.repeat_interleave(torch.arange(len(sizes)), torch.tensor(sizes, dtype=torch.long)),
        sizes=sizes,
        extra={"diameter": graph_diameters(records)} if diameters else {},
    )
