"""Per-variable feasibility probabilities from a trained model (what Alg. 1 thresholds)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

from gnn.checkpoint import load_checkpoint
from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.records import GraphRecord


def load_model(path: str | Path) -> nn.Module:
    """A checkpoint's model, in eval mode."""
    return load_checkpoint(path)[0]


def predict(
    model: nn.Module, records: Sequence[GraphRecord], batch_size: int = 64, rounds: int | None = None
) -> list[np.ndarray]:
    """p(feasible) per variable, one array per record; `rounds` overrides the GNN's K."""
    model.eval()
    device = next(model.parameters()).device
    out: list[np.ndarray] = []
    with torch.no_grad():
        for i in range(0, len(records), batch_size):
            batch = model.collate(records[i : i + batch_size]).to(device)
            out.extend(batch.split(torch.sigmoid(model(batch, rounds=rounds))))
    return out


def scores(model: nn.Module, nlp_or_record: FactoredNLP | GraphRecord, rounds: int | None = None) -> np.ndarray:
    """p(feasible) of each variable of one NLP (in `nlp.keys` order) or record."""
    rec = nlp_or_record if isinstance(nlp_or_record, GraphRecord) else GraphRecord.from_nlp(nlp_or_record)
    return predict(model, [rec], rounds=rounds)[0]
