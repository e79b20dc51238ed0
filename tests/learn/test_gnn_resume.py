"""Training survives an interrupt: the same command resumes from the last finished epoch, to the same weights."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from gnn.checkpoint import load_checkpoint
from gnn.errors import ModelMismatchError
from gnn.resume import state_path
from gnn.train import train
from gtsam_fnlp.records import GraphRecord
from tests.learn.test_gnn import SMALL_GNN, records  # noqa: F401  (the module's fixture: seven labelled two-arm plans)

ROOT = Path(__file__).resolve().parents[2]
EPOCHS = 100


def dataset(records: list[GraphRecord], folder: Path) -> str:
    from gnn.dataset import DatasetWriter
    from manip_factors.datagen import SCHEMA

    DatasetWriter(str(folder), {"test": "resume"}, len(records), len(records), SCHEMA).write(0, list(records))
    return str(folder)


def command(data: str, out: Path, *extra: str) -> list[str]:
    small = [a for k, v in SMALL_GNN.items() for a in ("--config", f"{k}={v}")]
    return [
        sys.executable,
        "-m",
        "gtsam_fnlp.cli",
        "train",
        "--data",
        data,
        "--out",
        str(out),
        "--epochs",
        str(EPOCHS),
        "--patience",
        str(EPOCHS),
        "--seed",
        "2",
        "--batch-size",
        "2",
        "--threads",
        "1",
        "--schedule",
        "cosine",
        "--val-fraction",
        "0.3",
        *small,
        "--json",
        *extra,
    ]


def run(cmd: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_an_interrupted_training_resumes_to_the_weights_of_an_uninterrupted_one(records, tmp_path: Path) -> None:
    data = dataset(records, tmp_path / "d")
    straight = tmp_path / "straight.pt"
    assert run(command(data, straight)).returncode == 0
    out = tmp_path / "resumed.pt"
    state = state_path(out)
    # a shell's background job (CI's may be one) ignores SIGINT, and children inherit that: give it back its default
    proc = subprocess.Popen(
        command(data, out),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # noqa: PLW1509
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not state.exists():
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)  # Ctrl-C, a few epochs in
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "the same command resumes" in err and not out.exists()
    finished = len(torch.load(state, weights_only=False)["history"])
    assert 1 <= finished < EPOCHS, "the interrupt should land after the first epoch and before the last"

    other = run(command(data, out, "--lr", "0.01"))  # another run's settings: refused, the state kept
    assert other.returncode == 1 and "lr: 0.001 there, 0.01 now" in other.stderr and state.exists()

    resumed = run(command(data, out))
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming from" in resumed.stderr and not state.exists()
    model_a, doc_a = load_checkpoint(straight)
    model_b, doc_b = load_checkpoint(out)
    assert doc_b["metrics"]["history"] == doc_a["metrics"]["history"]
    assert (
        len(doc_b["metrics"]["history"]) == EPOCHS and doc_a["metrics"]["best_epoch"] == doc_b["metrics"]["best_epoch"]
    )
    for (k, x), (_, y) in zip(model_a.state_dict().items(), model_b.state_dict().items()):
        assert torch.equal(x, y), k
    assert json.loads(resumed.stdout)["epochs_run"] == EPOCHS


def test_an_unreadable_state_is_a_clear_error_and_is_kept(records, tmp_path: Path) -> None:
    out = tmp_path / "m.pt"
    state = state_path(out)
    state.write_bytes(b"not a torch file")
    with pytest.raises(ModelMismatchError, match="not a readable training state"):
        train(records, "gnn", epochs=2, seed=1, config=SMALL_GNN, out=out)
    assert state.read_bytes() == b"not a torch file" and not out.exists()
    result = train(records, "gnn", epochs=2, seed=1, config=SMALL_GNN, out=out, resume=False)  # --fresh
    assert out.exists() and not state.exists() and result.metrics["epochs_run"] == 2


def test_the_cosine_schedule_decays_the_learning_rate_to_zero(records) -> None:
    result = train(
        records,
        "gnn",
        epochs=4,
        seed=1,
        config=SMALL_GNN,
        schedule="cosine",
        patience=4,
        select="auc",
        val_fraction=0.3,
    )
    lrs = [h["lr"] for h in result.history]
    assert lrs[0] == pytest.approx(1e-3) and all(a > b for a, b in itertools.pairwise(lrs)) and lrs[-1] > 0
    assert result.metrics["lr"] == 1e-3 and result.metrics["schedule"] == "cosine"
    aucs = [h["val_auc"] for h in result.history]
    assert result.metrics["best_epoch"] == 1 + aucs.index(max(aucs))
    with pytest.raises(ValueError, match="unknown learning-rate schedule 'step'"):
        train(records, "gnn", epochs=1, config=SMALL_GNN, schedule="step")
