"""The paper's GNN (§IV-C): message passing on the Factored-NLP's own bipartite structure.

Per round, each constraint a of edge type k runs Message_k on the concatenation of its
variables' current features in the constraint's fixed order and emits one n_μ message per
variable; each variable takes the element-wise max of its incoming messages (zeros if none)
and runs the shared Update on [agg, z]. K rounds share their weights, so K can be raised at
inference for bigger graphs. A Classifier on z^K gives the logit of "variable is feasible".
The only inputs are z⁰ and the graph — no time index, no entity identity — which is what lets
it generalise to more objects, robots and steps. z⁰ passes a small encoder to n_z first (the
paper starts from z⁰ itself; the encoder lets n_z differ from the feature width).

Written with plain torch scatter ops, not PyTorch Geometric: it adds no dependency (and no
compiled extension to match to the torch build), and PyG's edge model is a set of (src, dst)
pairs while a constraint here is an *ordered* tuple of any arity whose message network
concatenates its variables in that order and answers each one separately — a (E, arity)
index tensor per kind plus one `scatter_reduce("amax")` is that, directly.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from gnn.batch import Batch, Vocabulary, collate
from gtsam_fnlp.records import GraphRecord


def mlp(sizes: Sequence[int], dropout: float = 0.0) -> nn.Sequential:
    """Linear layers with ReLU (and dropout, when > 0) between them, none after the last."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


class Standardizer(nn.Module):
    """Per-column (x - mean) / std with statistics fitted on the training data, saved with the model."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self._sums: list[torch.Tensor] | None = None

    def observe(self, x: torch.Tensor) -> None:
        """Accumulate rows of `x` (call `finish` after the last)."""
        x = x.detach().double().reshape(-1, self.mean.shape[0])
        s = [torch.tensor(float(x.shape[0]), dtype=torch.float64), x.sum(0), (x * x).sum(0)]
        self._sums = s if self._sums is None else [a + b for a, b in zip(self._sums, s)]

    def finish(self) -> None:
        if self._sums is None:
            return
        n, s1, s2 = self._sums
        mean = s1 / n.clamp(min=1)
        std = (s2 / n.clamp(min=1) - mean * mean).clamp(min=0).sqrt()
        constant = std < 1e-6  # a column that never varies (e.g. padding): leave it as it is
        self.mean.copy_(torch.where(constant, torch.zeros_like(mean), mean).float())
        self.std.copy_(torch.where(constant, torch.ones_like(std), std).float())
        self._sums = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


@dataclass
class GNNConfig:
    """Sizes of the GNN: n_z, n_μ, the hidden width of every MLP, and K."""

    hidden: int = 64  # n_z, the variable feature size after the input encoder
    message: int = 64  # n_μ
    width: int = 128  # hidden layer of the encoder, Message, Update and Classifier MLPs
    rounds: int = 4  # K
    residual: bool = True  # z' = z + Update([agg, z]): extra rounds at inference then refine, not overwrite
    dropout: float = 0.0  # on the hidden layer of the Message, Update and Classifier MLPs, in training only
    # D, the training graphs' median diameter (`fnlp train` sets it). At inference a graph of diameter d then runs
    # `scaled_rounds(K, d, D)` rounds, more than K on graphs longer than those trained on; 0: K on every graph.
    reference_diameter: float = 0.0


def scaled_rounds(rounds: int, diameter: int, reference: float) -> int:
    """K·d/D rounds (rounded), never fewer than K: information then crosses a longer graph as far, relatively,
    as it crossed the graphs of the training set (paper §IV-C: K can be raised at inference for bigger graphs)."""
    if reference <= 0:
        return rounds
    return max(rounds, round(rounds * diameter / reference))


def median_diameter(records: Sequence[GraphRecord]) -> float:
    """The median diameter of `records`' graphs: the D of `scaled_rounds` for a model trained on them."""
    return float(np.median([r.diameter() for r in records])) if records else 0.0


def observe_all(model: nn.Module, records: Sequence[GraphRecord], batch_size: int = 256, device: str = "cpu") -> None:
    """Fit `model`'s input standardizer on `records` (the GNN's and the baselines' `observe` / `finish_observing`)."""
    for i in range(0, len(records), batch_size):
        model.observe(model.collate(records[i : i + batch_size]).to(device))
    model.finish_observing()


class GNN(nn.Module):
    """Encoder(z⁰) → K × (Message_kind, max, Update) → Classifier; forward gives per-variable logits."""

    arch = "gnn"

    def __init__(self, vocab: Vocabulary, config: GNNConfig | None = None) -> None:
        super().__init__()
        self.vocab, self.config = vocab, config or GNNConfig()
        c = self.config
        self.normalize = Standardizer(vocab.feature_dim)
        self.encoder = mlp([vocab.feature_dim, c.width, c.hidden])
        self.messages = nn.ModuleList(
            mlp([a * c.hidden, c.width, a * c.message], c.dropout) for _, a in vocab.edge_types
        )
        self.update = mlp([c.message + c.hidden, c.width, c.hidden], c.dropout)
        self.classifier = mlp([c.hidden, c.width, 1], c.dropout)

    @property
    def reads_diameters(self) -> bool:
        """Whether inference scales K with each graph's diameter (the batch must then carry them)."""
        return self.config.reference_diameter > 0

    def collate(self, records: Sequence[GraphRecord]) -> Batch:
        """The batch; with a reference diameter, also each graph's diameter (`extra["diameter"]`)."""
        return collate(records, self.vocab, diameters=self.reads_diameters)

    def graph_rounds(self, batch: Batch) -> list[int] | None:
        """Each graph's scaled K at inference, or None where every graph runs K."""
        diameters = batch.extra.get("diameter")
        if not self.reads_diameters or diameters is None:
            return None
        c = self.config
        return [scaled_rounds(c.rounds, int(d), c.reference_diameter) for d in diameters.tolist()]

    def observe(self, batch: Batch) -> None:
        """Feed the input statistics of a training batch to the standardizer."""
        self.normalize.observe(batch.x)

    def finish_observing(self) -> None:
        self.normalize.finish()

    def aggregate(self, z: torch.Tensor, edges: Sequence[torch.Tensor]) -> torch.Tensor:
        """Element-wise max over each variable's incoming messages; zeros where none arrive."""
        targets, messages = [], []
        for net, index in zip(self.messages, edges):
            if index.numel() == 0:
                continue
            count, arity = index.shape
            out = net(z[index].reshape(count, arity * z.shape[1]))  # [z_i1, ..., z_ia] in constraint order
            messages.append(out.reshape(count * arity, -1))  # row e·arity + j: message to index[e, j]
            targets.append(index.reshape(-1))
        agg = z.new_zeros(z.shape[0], self.config.message)
        if not messages:
            return agg
        target = torch.cat(targets).unsqueeze(1).expand(-1, self.config.message)
        return agg.scatter_reduce(0, target, torch.cat(messages), reduce="amax", include_self=False)

    def forward(self, batch: Batch, rounds: int | None = None) -> torch.Tensor:
        """Logit of p(feasible) per variable; `rounds` overrides K for every graph.

        Without it, training runs K rounds and inference each graph's scaled K where the batch holds the
        graphs' diameters (`collate`): a graph that is done keeps its features while longer ones go on.
        """
        z = self.encoder(self.normalize(batch.x))
        per_graph = self.graph_rounds(batch) if rounds is None and not self.training else None
        if not per_graph or z.shape[0] == 0:
            per_variable, total = None, self.config.rounds if rounds is None else rounds
        else:
            per_variable = torch.tensor(per_graph, device=z.device)[batch.graph].unsqueeze(1)
            total = max(per_graph)
        for k in range(total):
            dz = self.update(torch.cat([self.aggregate(z, batch.edges), z], dim=1))
            new = z + dz if self.config.residual else dz
            z = new if per_variable is None else torch.where(per_variable > k, new, z)
        return self.classifier(z).squeeze(1)

    def config_dict(self) -> dict[str, Any]:
        return asdict(self.config)


def weighted_bce(logits: torch.Tensor, y: torch.Tensor, weights: tuple[float, float]) -> torch.Tensor:
    """Binary cross-entropy with weight weights[0] on infeasible (y=0) and weights[1] on feasible variables."""
    w = torch.where(y > 0.5, weights[1], weights[0])
    return nn.functional.binary_cross_entropy_with_logits(logits, y, weight=w)


def class_weights(y: torch.Tensor, balance: float = 1.0) -> tuple[float, float]:
    """Weights (n / (2 n_c))^balance: 1 balances the classes (the rarer, usually infeasible, weighs more),
    0 weighs every variable alike, in between tempers the balance."""
    if not 0.0 <= balance <= 1.0:
        raise ValueError(f"class balance must lie in [0, 1], got {balance}")
    n, n1 = float(y.numel()), float(y.sum())
    n0 = n - n1
    return ((n / (2 * n0)) ** balance if n0 else 1.0, (n / (2 * n1)) ** balance if n1 else 1.0)
