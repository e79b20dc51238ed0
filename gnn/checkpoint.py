"""Models by architecture name, and checkpoints: weights, config, feature width, vocabulary, metrics
(an ensemble's: its members' checkpoints whole)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch
from torch import nn

from gnn.baselines import BaselineConfig, MLPBaseline, MLPSeqBaseline
from gnn.batch import Vocabulary
from gnn.ensemble import Ensemble
from gnn.errors import ModelMismatchError
from gnn.model import GNN, GNNConfig
from gtsam_fnlp.files import atomic_write

FORMAT = "gtsam-fnlp-model/1"
ARCHS: dict[str, tuple[type[nn.Module], type]] = {
    "gnn": (GNN, GNNConfig),
    "mlp": (MLPBaseline, BaselineConfig),
    "mlp_seq": (MLPSeqBaseline, BaselineConfig),
}


def build_model(arch: str, vocab: Vocabulary, config: dict[str, Any] | None = None) -> nn.Module:
    """A fresh model of `arch` ("gnn", "mlp", "mlp_seq") reading `vocab`'s data."""
    if arch not in ARCHS:
        raise ModelMismatchError(f"unknown architecture {arch!r}; known: {', '.join(ARCHS)}")
    cls, config_cls = ARCHS[arch]
    try:
        cfg = config_cls(**(config or {}))
    except TypeError as err:
        raise ModelMismatchError(f"bad {arch} config: {err}") from err
    return cls(vocab, cfg)


def atomic_save(obj: Any, path: str | Path) -> None:
    """torch.save through `gtsam_fnlp.files.atomic_write` (temporary file, fsync, rename): no reader sees half a file."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, buffer.getvalue())


def save_checkpoint(path: str | Path, model: nn.Module, metrics: dict[str, Any] | None = None) -> None:
    """torch.save of a plain dict, written atomically."""
    doc = {
        "format": FORMAT,
        "arch": model.arch,
        "config": model.config_dict(),
        "feature_dim": model.vocab.feature_dim,
        "vocabulary": model.vocab.to_dict(),
        "state_dict": model.state_dict(),
        "metrics": dict(metrics or {}),
    }
    atomic_save(doc, path)


def load_checkpoint(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """The model (in eval mode) and the checkpoint's dict; a clear error on anything else."""
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as err:
        raise ModelMismatchError(f"{path}: no such model file") from err
    except Exception as err:  # torch raises pickle/zip errors of many types on a corrupt file
        raise ModelMismatchError(f"{path}: not a model checkpoint ({type(err).__name__}: {err})") from err
    return model_from_doc(doc, path), doc


def model_from_doc(doc: Any, path: str | Path) -> nn.Module:
    """The model a checkpoint dict describes (an ensemble's members in turn), in eval mode."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ModelMismatchError(f"{path}: not a {FORMAT} checkpoint (format: {found!r})")
    if doc["arch"] == "ensemble":
        return Ensemble([model_from_doc(member, path) for member in doc["members"]]).eval()
    model = build_model(doc["arch"], Vocabulary.from_dict(doc["vocabulary"]), doc["config"])
    try:
        model.load_state_dict(doc["state_dict"])
    except RuntimeError as err:
        raise ModelMismatchError(f"{path}: weights do not fit the {doc['arch']} config it names ({err})") from err
    model.eval()
    if "class_weights" in doc["metrics"]:  # the training loss's weights (infeasible, feasible)
        model.class_weights = tuple(float(w) for w in doc["metrics"]["class_weights"])
    return model


def with_reference_diameter(doc: dict[str, Any], reference: float) -> dict[str, Any]:
    """A checkpoint dict whose GNNs (an ensemble's members in turn) scale K against `reference`."""
    if doc["arch"] == "ensemble":
        return {**doc, "members": [with_reference_diameter(m, reference) for m in doc["members"]]}
    if doc["arch"] != "gnn":
        return doc
    return {**doc, "config": {**doc["config"], "reference_diameter": float(reference)}}


def save_ensemble(path: str | Path, members: list[str | Path], reference_diameter: float | None = None) -> nn.Module:
    """One checkpoint holding the checkpoints `members` whole (`gnn.ensemble`); the ensemble, checked, back.

    `reference_diameter` sets every GNN member's D (`gnn.model.scaled_rounds`), e.g. for members trained before
    `fnlp train` stored it."""
    docs = [load_checkpoint(m)[1] for m in members]
    if reference_diameter is not None:
        docs = [with_reference_diameter(doc, reference_diameter) for doc in docs]
    model = Ensemble([model_from_doc(doc, m) for doc, m in zip(docs, members)]).eval()  # refuses mismatched members
    metrics = {"members": [str(m) for m in members], "member_arch": model.member_arch}
    if hasattr(model, "class_weights"):
        metrics["class_weights"] = list(model.class_weights)
    atomic_save({"format": FORMAT, "arch": "ensemble", "members": docs, "metrics": metrics}, path)
    return model
