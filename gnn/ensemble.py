"""An ensemble of GNNs trained alike from different seeds: the mean of their logits.

Seeds of one recipe rank held-out variables differently (the model card: 0.8–2.4 AUC points
apart), so averaging their logits ranks better than a member; Alg. 1 pays one forward pass per
member, milliseconds against the NLP solves. All members read the same vocabulary and collate alike.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from gnn.batch import Batch
from gnn.errors import ModelMismatchError
from gtsam_fnlp.records import GraphRecord


class Ensemble(nn.Module):
    """Members of one architecture and vocabulary; forward is the mean of their logits."""

    arch = "ensemble"

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise ModelMismatchError("an ensemble needs at least one member")
        first = members[0]
        for m in members[1:]:
            if m.arch != first.arch or m.vocab != first.vocab:
                raise ModelMismatchError(
                    f"ensemble members must share architecture and vocabulary: {first.arch} over "
                    f"{first.vocab.edge_types} ({first.vocab.feature_dim} features) against {m.arch} over "
                    f"{m.vocab.edge_types} ({m.vocab.feature_dim})")
            if getattr(m, "class_weights", None) != getattr(first, "class_weights", None):
                raise ModelMismatchError("ensemble members must be trained with the same class weights, "
                                         "so that their scores mean the same")
        self.members = nn.ModuleList(members)
        self.vocab = first.vocab
        if hasattr(first, "class_weights"):
            self.class_weights = first.class_weights

    @property
    def member_arch(self) -> str:
        return self.members[0].arch

    def collate(self, records: Sequence[GraphRecord]) -> Batch:
        return self.members[0].collate(records)

    def forward(self, batch: Batch, rounds: int | None = None) -> torch.Tensor:
        """Mean logit of p(feasible) per variable; `rounds` goes to every member (the GNN's K)."""
        return torch.stack([m(batch, rounds=rounds) for m in self.members]).mean(0)

    def config_dict(self) -> dict[str, Any]:
        return {"members": len(self.members), "member_arch": self.member_arch}
