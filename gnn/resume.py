"""Resumable training: the whole loop state after each epoch, beside the checkpoint it will become.

`fnlp train` writes `MODEL.state` after every epoch (atomically) and deletes it once `MODEL` is
written; the same command run again after an interrupt resumes from the last finished epoch and
ends with the weights an uninterrupted run gives. A state written by other settings or other data
is refused with the settings that differ, never overwritten.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from gnn.checkpoint import atomic_save
from gnn.errors import ModelMismatchError
from gtsam_fnlp.records import GraphRecord

FORMAT = "gtsam-fnlp-train-state/1"


def state_path(out: str | Path) -> Path:
    """Where the training state of checkpoint `out` lives: `out` + ".state"."""
    out = Path(out)
    return out.with_name(out.name + ".state")


def records_digest(records: Sequence[GraphRecord]) -> str:
    """A hash of the records' features, graphs and labels: a resumed run must train on the same data."""
    h = hashlib.sha256()
    for r in records:
        for array in (r.features, r.labels):
            a = np.ascontiguousarray(array)
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
        h.update(repr(r.constraint_kinds).encode())
        h.update(repr(r.constraint_vars).encode())
    return h.hexdigest()


def weights_digest(model: nn.Module) -> str:
    """A short hash of a model's weights: what a resumed run checks it starts from."""
    h = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def save_state(path: Path, signature: dict[str, Any], loop: dict[str, Any]) -> None:
    """The loop state (model, optimizer, schedule, RNGs, history, best so far) with the run's signature."""
    atomic_save({"format": FORMAT, "signature": signature, **loop}, path)


def load_state(path: Path, signature: dict[str, Any]) -> dict[str, Any]:
    """The loop state at `path`; a clear error if it is unreadable or another run's."""
    try:
        doc = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a truncated or foreign file: torch raises pickle/zip errors of many types
        raise ModelMismatchError(
            f"{path}: not a readable training state ({type(err).__name__}: {err}); "
            "delete it or pass --fresh to start over"
        ) from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ModelMismatchError(f"{path}: not a {FORMAT} file; delete it or pass --fresh to start over")
    saved = doc["signature"]
    differ = sorted(k for k in set(saved) | set(signature) if saved.get(k) != signature.get(k))
    if differ:
        what = "; ".join(f"{k}: {saved.get(k)!r} there, {signature.get(k)!r} now" for k in differ)
        raise ModelMismatchError(
            f"{path} is the state of a run with other settings ({what}); "
            "rerun with those, or pass --fresh to discard it"
        )
    return doc


def rng_states(rng: np.random.Generator) -> dict[str, Any]:
    """Both random streams the loop draws from (numpy: batch order, augmentation; torch: dropout)."""
    return {"numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}


def restore_rngs(doc: dict[str, Any], rng: np.random.Generator) -> None:
    rng.bit_generator.state = doc["numpy_rng"]
    torch.set_rng_state(doc["torch_rng"])
