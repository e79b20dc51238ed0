"""An ensemble of GNNs trained alike from different seeds: the mean of their logits.

Seeds of one recipe rank held-out variables differently (the model card: 0.8–2.4 AUC points
apart), so averaging their logits ranks better than a member; Alg. 1 pays one forward pass per
member, milliseconds against the NLP solves. All members read the same vocabulary and collate alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

from gnn.batch import Batch, graph_diameters
from gnn.errors import ModelMismatchError
from gtsam_fnlp.records import GraphRecord

WEIGHT_TOLERANCE = 1.25  # the most two members' odds ratios w_feas / w_inf may differ by


def mean_class_weights(weights: Sequence[tuple[float, float] | None]) -> tuple[float, float]:
    """The members' loss weights, averaged as the logits are: geometric means, so the ensemble's even-odds
    score (`gnn.method.even_odds_delta`) sits at the mean of the members' logit offsets log(w_feas / w_inf).

    Seeds of one recipe split the data differently and so weigh a little differently (a few %); members
    trained with another class balance mean another thing by a score, and are refused.
    """
    if any(w is None for w in weights):
        raise ModelMismatchError("ensemble members must all carry their training class weights, or none")
    ratios = [w[1] / w[0] for w in weights]
    if max(ratios) > WEIGHT_TOLERANCE * min(ratios):
        raise ModelMismatchError(
            f"ensemble members were trained with other class weights (w_feas / w_inf from {min(ratios):.3g} to "
            f"{max(ratios):.3g}): their scores mean different odds; ensemble models of one --class-balance"
        )
    logs = np.log(np.asarray(weights, dtype=np.float64)).mean(0)
    return float(np.exp(logs[0])), float(np.exp(logs[1]))


class Ensemble(nn.Module):
    """Members of one architecture, vocabulary and class weighting; forward is the mean of their logits."""

    arch = "ensemble"

    def __init__(self, members: Sequence[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise ModelMismatchError("an ensemble needs at least one member")
        first = members[0]
        for m in members[1:]:
            if "ensemble" in (m.arch, first.arch) and m.arch != first.arch:
                raise ModelMismatchError(
                    "an ensemble cannot be a member beside single models: pass its members' "
                    "checkpoints instead (its card or `fnlp ensemble --json` names them)"
                )
            if m.arch != first.arch or m.vocab != first.vocab:
                raise ModelMismatchError(
                    f"ensemble members must share architecture and vocabulary: {first.arch} over "
                    f"{first.vocab.edge_types} ({first.vocab.feature_dim} features) against {m.arch} over "
                    f"{m.vocab.edge_types} ({m.vocab.feature_dim})"
                )
        self.members = nn.ModuleList(members)
        self.vocab = first.vocab
        weights = [getattr(m, "class_weights", None) for m in members]
        if any(w is not None for w in weights):
            self.class_weights = mean_class_weights(weights)

    @property
    def member_arch(self) -> str:
        """The architecture of the models averaged (through nested ensembles)."""
        first = self.members[0]
        return getattr(first, "member_arch", first.arch)

    def collate(self, records: Sequence[GraphRecord]) -> Batch:
        """The first member's batch, with the graphs' diameters where any member scales its K (each by its own rule)."""
        batch = self.members[0].collate(records)
        if "diameter" not in batch.extra and self.reads_diameters:
            batch.extra["diameter"] = graph_diameters(records)
        return batch

    @property
    def reads_diameters(self) -> bool:
        return any(getattr(m, "reads_diameters", False) for m in self.members)

    def forward(self, batch: Batch, rounds: int | None = None) -> torch.Tensor:
        """Mean logit of p(feasible) per variable; `rounds` goes to every member (the GNN's K)."""
        return torch.stack([m(batch, rounds=rounds) for m in self.members]).mean(0)
