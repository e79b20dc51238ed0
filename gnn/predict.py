"""Per-variable feasibility probabilities from a trained model (what Alg. 1 thresholds)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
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


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Within the block torch uses `n` intra-op threads (None: as set); the setting is restored after."""
    before = torch.get_num_threads()
    if n is not None:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def scores(
    model: nn.Module, nlp_or_record: FactoredNLP | GraphRecord, rounds: int | None = None, threads: int | None = 1
) -> np.ndarray:
    """p(feasible) of each variable of one NLP (in `nlp.keys` order) or record.

    One NLP's matrices are small, and on a shared machine torch's threads wait on each other: on one thread
    (the default; None keeps torch's setting) the shipped ensemble's median was 17 ms per +Actions NLP, on
    torch's two 15 ms on an idle machine, 33 ms beside one spinning process and 287 ms beside a `fnlp bench`
    (`python bench/studies/bench_scoring_threads.py [--busy 1]`; the last beside a Table III run).
    """
    rec = nlp_or_record if isinstance(nlp_or_record, GraphRecord) else GraphRecord.from_nlp(nlp_or_record)
    with torch_threads(threads):
        return predict(model, [rec], rounds=rounds)[0]
