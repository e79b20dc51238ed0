"""Training from a trained GNN (`fnlp train --init`): its weights as the start, z⁰ possibly wider.

A domain that appends a column to z⁰ (the manipulation builder's reach error, say) would otherwise have to
relabel and retrain from scratch on every folder the old model read. `warm_start` gives a GNN for the new
vocabulary that answers exactly as the old one at epoch 0: the old columns keep the old model's standardizer
and encoder weights, the appended ones enter the encoder with zero weight (standardized on the training data),
so training can only learn to use them. Columns are matched by position, so new ones must be appended.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from gnn.batch import Vocabulary
from gnn.checkpoint import build_model, load_checkpoint
from gnn.ensemble import Ensemble
from gnn.errors import ModelMismatchError
from gnn.model import GNN, observe_all
from gtsam_fnlp.records import GraphRecord


def load_init(path: str | Path, member: int | None = None) -> GNN:
    """The GNN a checkpoint holds, or member `member` of an ensemble of GNNs; a clear error otherwise."""
    model = load_checkpoint(path)[0]
    if isinstance(model, Ensemble):
        if member is None:
            raise ModelMismatchError(
                f"{path} is an ensemble of {len(model.members)}: name the member to start "
                f"from (--init-member 0..{len(model.members) - 1})"
            )
        if not 0 <= member < len(model.members):
            raise ModelMismatchError(f"{path} has members 0..{len(model.members) - 1}; there is no member {member}")
        model = model.members[member]
    elif member is not None:
        raise ModelMismatchError(f"{path} is a single {model.arch} model, not an ensemble: drop --init-member")
    if not isinstance(model, GNN):
        raise ModelMismatchError(f"{path}: training starts from a GNN only, not a {getattr(model, 'arch', '?')}")
    return model


def warm_start(
    init: GNN, vocab: Vocabulary, train_set: Sequence[GraphRecord], config: dict[str, Any] | None = None
) -> GNN:
    """A GNN with `init`'s weights and message networks, reading `vocab`'s feature width; appended feature columns
    start with zero encoder weight. The data may lack kinds `init` knows, not hold new ones.

    `config` overrides entries of `init`'s config that do not change a weight's shape (K, dropout, D).
    """
    missing = sorted(set(vocab.edge_types) - set(init.vocab.edge_types))
    if missing:
        raise ModelMismatchError(
            f"the data has {len(missing)} constraint kind/arity the initial model has no message network for "
            f"({', '.join(f'{k}/{a}' for k, a in missing)})"
        )
    vocab = Vocabulary(init.vocab.edge_types, vocab.feature_dim)  # a kind the data lacks keeps its network
    old, new = init.vocab.feature_dim, vocab.feature_dim
    if new < old:
        raise ModelMismatchError(
            f"the data has feature width {new}; the initial model reads {old}, and columns can only be appended"
        )
    model = build_model("gnn", vocab, {**init.config_dict(), **(config or {})})
    observe_all(model, train_set)  # the appended columns' statistics; the old ones are init's, below
    state = {k: v.clone() for k, v in init.state_dict().items()}
    mean, std = model.normalize.mean.clone(), model.normalize.std.clone()
    mean[:old], std[:old] = state["normalize.mean"], state["normalize.std"]
    state["normalize.mean"], state["normalize.std"] = mean, std
    first = state["encoder.0.weight"]  # (width, old): the one layer that reads z⁰'s columns
    state["encoder.0.weight"] = torch.cat([first, first.new_zeros(first.shape[0], new - old)], dim=1)
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        raise ModelMismatchError(f"--config changes a weight's shape of the initial model ({err})") from err
    return model


def train_appended_only(model: GNN, old_dim: int) -> None:
    """Freeze every weight but the encoder's for the columns after `old_dim`: what the new z⁰ entries mean is
    learnt while what the start learnt from many more plans stays (a small set then cannot overwrite it)."""
    if model.vocab.feature_dim <= old_dim:
        raise ModelMismatchError(f"the data has no column beyond the initial model's {old_dim} to train")
    for param in model.parameters():
        param.requires_grad_(False)
    weight = model.encoder[0].weight
    weight.requires_grad_(True)
    mask = torch.zeros_like(weight)
    mask[:, old_dim:] = 1.0
    weight.register_hook(lambda grad: grad * mask)
