"""Training any of the three architectures on GraphRecords, with one recipe so budgets match.

Same split, batches, optimizer (Adam), epochs, early stopping and class weights for every
arch; deterministic from `seed` (torch.manual_seed, a numpy Generator for split and order).
"""

from __future__ import annotations

import copy
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from gnn.baselines import BaselineConfig
from gnn.batch import Batch, Vocabulary
from gnn.checkpoint import ARCHS, build_model, save_checkpoint
from gnn.errors import ModelMismatchError
from gnn.evaluate import ranking_auc
from gnn.model import GNN, class_weights, median_diameter, observe_all, weighted_bce
from gnn.resume import load_state, records_digest, restore_rngs, rng_states, save_state, state_path, weights_digest
from gnn.warm import train_appended_only, warm_start
from gtsam_fnlp.records import GraphRecord


@dataclass
class TrainResult:
    """The trained model (best validation epoch), per-epoch history and summary metrics."""

    model: nn.Module
    history: list[dict[str, Any]] = field(default_factory=list)
    metrics: dict[str, Any] = field(default_factory=dict)


def split(records: Sequence[GraphRecord], val_fraction: float, rng: np.random.Generator) -> tuple[list, list]:
    """Records (not variables) into train and validation; at least one training record."""
    order = rng.permutation(len(records))
    n_val = min(round(val_fraction * len(records)), len(records) - 1)
    return [records[i] for i in order[n_val:]], [records[i] for i in order[:n_val]]


def chunks(items: Sequence, size: int) -> list[Sequence]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def accuracies(logits: torch.Tensor, y: torch.Tensor) -> tuple[float | None, float | None]:
    """(accuracy on feasible, accuracy on infeasible variables) at p = 0.5; None for an absent class."""
    pred = logits >= 0
    feas, infeas = y > 0.5, y <= 0.5
    acc = lambda m, want: float((pred[m] == want).float().mean()) if m.any() else None  # noqa: E731
    return acc(feas, True), acc(infeas, False)


def evaluate_batches(model: nn.Module, batches: Sequence[Batch], weights: tuple[float, float]) -> dict[str, Any]:
    """Weighted loss and the two accuracies over precollated batches."""
    model.eval()
    with torch.no_grad():
        logits = torch.cat([model(b) for b in batches])
        y = torch.cat([b.y for b in batches])
    acc_f, acc_i = accuracies(logits, y)
    auc = ranking_auc(torch.sigmoid(logits).cpu().numpy(), (y <= 0.5).cpu().numpy())
    return {"loss": float(weighted_bce(logits, y, weights)), "acc_feasible": acc_f, "acc_infeasible": acc_i, "auc": auc}


def plot_curve(
    history: Sequence[dict[str, float]], path: str | Path, title: str, best_epoch: int | None = None
) -> list[str]:
    """Loss (train, validation) and validation accuracies per epoch, the selected epoch marked, as a PNG."""
    return plot_curves([(title, history, best_epoch)], path, title)


def _plot_member(axes, color: str, label: str, history: Sequence[dict[str, Any]], best: int | None):
    """One member's curves on (loss, accuracy) axes, its selected epoch marked; (legend handle, accuracies)."""
    from matplotlib.lines import Line2D

    ax1, ax2 = axes
    epochs = [h["epoch"] for h in history]

    def series(key: str) -> list[float]:
        return [np.nan if h.get(key) is None else h[key] for h in history]

    ax1.plot(epochs, series("train_loss"), color=color, ls="--", lw=1)
    accuracies: list[float] = []
    if any("val_loss" in h for h in history):
        ax1.plot(epochs, series("val_loss"), color=color, lw=1.3)
        ax2.plot(epochs, series("val_acc_feasible"), color=color, lw=1.3)
        ax2.plot(epochs, series("val_acc_infeasible"), color=color, ls=":", lw=1.5)
        accuracies = series("val_acc_feasible") + series("val_acc_infeasible")
    row = next((h for h in history if h["epoch"] == best), None)
    if row is None:
        return Line2D([], [], color=color, lw=2, label=label), accuracies
    for ax in axes:
        ax.axvline(best, color=color, lw=0.8, ls="-.", alpha=0.7)
    ax1.plot([best], [row.get("val_loss", row["train_loss"])], marker="*", ms=13, color=color, mec="black")
    return Line2D([], [], color=color, lw=2, label=f"{label}: epoch {best} of {epochs[-1]} kept"), accuracies


def plot_curves(
    members: Sequence[tuple[str, Sequence[dict[str, Any]], int | None]], path: str | Path, title: str
) -> list[str]:
    """Each (label, history, selected epoch) in its colour: loss left (train dashed, validation solid),
    validation accuracies right (feasible solid, infeasible dotted), the selected epoch a line and a star.
    Returns the legend's labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    handles, accuracies = [], [np.nan]
    for i, (label, history, best) in enumerate(members):
        handle, accs = _plot_member(axes, f"C{i}", label, history, best)
        handles.append(handle)
        accuracies += accs
    styles = [
        ("train loss", "--", None),
        ("validation loss", "-", None),
        ("feasible accuracy", "-", None),
        ("infeasible accuracy", ":", None),
        ("selected epoch (the weights kept)", "none", "*"),
    ]
    handles += [Line2D([], [], color="0.3", ls=ls, marker=m, ms=11, label=name) for name, ls, m in styles]
    low = max(0.0, np.nanmin(accuracies) - 0.05) if np.isfinite(accuracies).any() else 0.0  # zoomed on the curves
    axes[0].set(xlabel="epoch", ylabel="weighted BCE", title="loss")
    axes[1].set(xlabel="epoch", ylabel="validation accuracy", ylim=(low, 1.01), title="validation accuracy")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=min(len(handles), 4), frameon=False)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return [h.get_label() for h in handles]


def plot_checkpoint(model: str | Path, path: str | Path) -> list[str]:
    """The training curves of a checkpoint's model, every member of an ensemble, from the histories it stores;
    the legend's labels back."""
    from gnn.checkpoint import load_checkpoint

    _, doc = load_checkpoint(model)
    members = doc["members"] if doc["arch"] == "ensemble" else [doc]
    curves = [
        (
            f"{m['arch']}, seed {m['metrics'].get('seed')}",
            m["metrics"].get("history", []),
            m["metrics"].get("best_epoch"),
        )
        for m in members
    ]
    kind = f"ensemble of {len(members)}" if doc["arch"] == "ensemble" else doc["arch"]
    return plot_curves(curves, path, f"{Path(model).name} ({kind}): training curves, selected epoch starred")


def _minus_mean_accuracy(row: dict[str, Any]) -> float:
    """Minus the mean of the validation accuracies (lower is better; train loss without validation)."""
    accs = [row.get("val_acc_feasible"), row.get("val_acc_infeasible")]
    accs = [a for a in accs if a is not None]
    return -sum(accs) / len(accs) if accs else row["train_loss"]


def _minus_auc(row: dict[str, Any]) -> float:
    """Minus the validation AUC (the ranking, whatever the threshold; train loss without validation)."""
    return -row["val_auc"] if row.get("val_auc") is not None else row["train_loss"]


SELECTIONS = {
    "loss": lambda row: row.get("val_loss", row["train_loss"]),
    "accuracy": _minus_mean_accuracy,
    "auc": _minus_auc,
}
SCHEDULES = ("constant", "cosine")


Augmenter = Callable[[GraphRecord, np.random.Generator], GraphRecord]
AUGMENTER_GROUP = "gtsam_fnlp.augmenters"  # entry points: builder name -> a domain's Augmenter


def augmenter(records: Sequence[GraphRecord]) -> Augmenter:
    """The training augmentation that the records' domain registers for its builder; a clear error if none.

    A domain knows which of its features move together under a change that keeps feasibility
    (manipulation: a planar motion of the whole scene, `manip_factors.augment`); gnn/ does not.
    """

    from gtsam_fnlp.extras import load_plugin, plugins

    names = {(r.meta.get("builder") or {}).get("name") for r in records}
    if len(names) != 1 or None in names:
        raise ModelMismatchError(f"augmentation needs records of one builder; these name {sorted(map(str, names))}")
    name = names.pop()
    found = plugins(AUGMENTER_GROUP)
    if name not in found:
        raise ModelMismatchError(
            f"no training augmentation is registered for builder {name!r} (known: {', '.join(sorted(found)) or 'none'})"
        )
    return load_plugin(found[name], f"the training augmentation of builder {name!r}")


def train(
    records: Sequence[GraphRecord],
    arch: str = "gnn",
    epochs: int = 50,
    seed: int = 0,
    *,
    config: dict[str, Any] | None = None,
    batch_size: int = 32,
    lr: float = 1e-3,
    weight_decay: float = 0.0,
    val_fraction: float = 0.1,
    patience: int = 10,
    select: str = "loss",
    out: str | Path | None = None,
    curve: str | Path | None = None,
    progress: bool = False,
    device: str = "cpu",
    augment: Augmenter | None = None,
    class_balance: float = 1.0,
    schedule: str = "constant",
    resume: bool = True,
    init: GNN | None = None,
    appended_only: bool = False,
) -> TrainResult:
    """Train `arch` on `records`; keep the weights of the best validation loss.

    With `out`, writes the checkpoint there and the training curve next to it (or at `curve`).
    `select` is the validation score that picks the epoch: "loss" (the weighted BCE) or
    "accuracy" (the mean of the feasible and infeasible accuracies, Table I's two numbers), which
    weighted BCE on noisy labels can disagree with. `weight_decay` is AdamW's (decoupled; 0 is
    plain Adam). Stops after `patience` epochs without a better one. `augment` (a domain's, see
    `augmenter`) redraws each training record every time it is batched; validation records stay as they are.
    `class_balance` tempers the loss's class weights (`gnn.model.class_weights`: 1 balanced, 0 none).
    `schedule` is the learning rate's: "constant", or "cosine" from `lr` to 0 over `epochs`.
    With `out`, the loop state is saved after every epoch (`gnn.resume`); with `resume`, a state left
    there by an interrupted run of the same settings and data is picked up, else it is discarded.
    `init` (a trained GNN, `gnn.warm`) is the start instead of fresh weights: its config, with `config`'s
    overrides, and its weights, widened to appended feature columns; with `appended_only`, only the encoder's
    weights of those columns train (`gnn.warm.train_appended_only`).
    """
    if arch not in ARCHS:
        raise ModelMismatchError(f"unknown architecture {arch!r}; known: {', '.join(ARCHS)}")
    if select not in SELECTIONS:
        raise ValueError(f"unknown selection {select!r}; known: {', '.join(SELECTIONS)}")
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown learning-rate schedule {schedule!r}; known: {', '.join(SCHEDULES)}")
    if not records:
        raise ModelMismatchError("no records to train on")
    if init is not None and arch != "gnn":
        raise ModelMismatchError(f"a trained GNN can start a GNN only, not a {arch}")
    if appended_only and (init is None or weight_decay):
        raise ValueError(
            "appended_only trains the appended columns of an init model, without weight decay "
            "(AdamW would decay the frozen columns)"
        )
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train_set, val_set = split(records, val_fraction, rng)
    vocab = Vocabulary.from_records(records)
    if init is not None:  # the start's D stays: its K was trained against it
        model = warm_start(init, vocab, train_set, config).to(device)
        config = model.config_dict()
        if appended_only:
            train_appended_only(model, init.vocab.feature_dim)
    else:
        if arch != "gnn":
            config = vars(BaselineConfig(**(config or {})).fit(records))
        else:  # K then scales at inference with a graph's diameter against the training graphs' (0 turns it off)
            config = {"reference_diameter": median_diameter(train_set), **(config or {})}
        model = build_model(arch, vocab, config).to(device)
        observe_all(model, train_set, batch_size, device)
    y_train = torch.from_numpy(np.concatenate([r.labels for r in train_set]))
    weights = class_weights(y_train, class_balance)
    model.class_weights = weights  # the score's even-odds point depends on them (gnn.method.even_odds_delta)
    val_batches = [model.collate(c).to(device) for c in chunks(val_set, batch_size)]
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    scheduler = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, epochs) if schedule == "cosine" else None

    history: list[dict[str, Any]] = []
    best, best_state, best_epoch, waited = float("inf"), copy.deepcopy(model.state_dict()), 0, 0
    saved_seconds = 0.0
    signature = {
        "arch": arch,
        "seed": seed,
        "epochs": epochs,
        "config": config,
        "batch_size": batch_size,
        "lr": lr,
        "weight_decay": weight_decay,
        "val_fraction": val_fraction,
        "patience": patience,
        "select": select,
        "class_balance": class_balance,
        "schedule": schedule,
        "device": device,
        "augment": getattr(augment, "__qualname__", None) if augment else None,
        "records": len(records),
        "data": records_digest(records),
        "init": weights_digest(init) if init is not None else None,
        "appended_only": appended_only,
    }
    state = state_path(out) if out is not None else None
    if state is not None and state.exists():
        if resume:
            doc = load_state(state, signature)
            model.load_state_dict(doc["model"])
            optimizer.load_state_dict(doc["optimizer"])
            if scheduler is not None:
                scheduler.load_state_dict(doc["scheduler"])
            restore_rngs(doc, rng)
            history, best_state, saved_seconds = doc["history"], doc["best_state"], doc["seconds"]
            best, best_epoch, waited = doc["best"], doc["best_epoch"], doc["waited"]
        else:
            state.unlink()
    start = time.perf_counter()
    if init is not None and not history:  # epoch 0 is the start itself: training keeps it unless an epoch beats it
        row = {
            "epoch": 0,
            "train_loss": evaluate_batches(
                model, [model.collate(c).to(device) for c in chunks(train_set, batch_size)], weights
            )["loss"],
        }
        if val_batches:
            row.update({f"val_{k}": v for k, v in evaluate_batches(model, val_batches, weights).items()})
        history.append(row)
        best, best_state, best_epoch = SELECTIONS[select](row), copy.deepcopy(model.state_dict()), 0
    first = history[-1]["epoch"] + 1 if history else 1
    if waited >= patience:  # the interrupted run had already stopped early
        first = epochs + 1
    bar = tqdm(
        range(first, epochs + 1),
        desc=f"train {arch}",
        file=sys.stderr,
        disable=not progress,
        leave=False,
        initial=first - 1,
        total=epochs,
    )
    for epoch in bar:
        model.train()
        total, count = 0.0, 0
        for idx in chunks(rng.permutation(len(train_set)), batch_size):
            chosen = [train_set[i] for i in idx]
            batch = model.collate([augment(r, rng) for r in chosen] if augment else chosen).to(device)
            loss = weighted_bce(model(batch), batch.y, weights)
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            optimizer.step()
            total, count = total + loss.item() * batch.y.numel(), count + batch.y.numel()
        row = {"epoch": epoch, "train_loss": total / max(count, 1), "lr": optimizer.param_groups[0]["lr"]}
        if scheduler is not None:
            scheduler.step()
        if val_batches:
            row.update({f"val_{k}": v for k, v in evaluate_batches(model, val_batches, weights).items()})
        history.append(row)
        score = SELECTIONS[select](row)
        if score < best - 1e-6:
            best, best_state, best_epoch, waited = score, copy.deepcopy(model.state_dict()), epoch, 0
        else:
            waited += 1
        if state is not None:
            save_state(
                state,
                signature,
                {
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "scheduler": scheduler.state_dict() if scheduler is not None else None,
                    **rng_states(rng),
                    "history": history,
                    "best_state": best_state,
                    "best": best,
                    "best_epoch": best_epoch,
                    "waited": waited,
                    "seconds": saved_seconds + time.perf_counter() - start,
                },
            )
        bar.set_postfix(loss=f"{row['train_loss']:.3f}", val=f"{row.get('val_loss', float('nan')):.3f}")
        if waited >= patience:
            break
    model.load_state_dict(best_state)
    model.to("cpu").eval()
    best_row = next((h for h in history if h["epoch"] == best_epoch), {})
    metrics = {
        "arch": arch,
        "seed": seed,
        "epochs": epochs,
        "epochs_run": history[-1]["epoch"] if history else 0,
        "best_epoch": best_epoch,
        "train_records": len(train_set),
        "val_records": len(val_set),
        "parameters": sum(p.numel() for p in model.parameters()),
        "class_weights": list(weights),
        "class_balance": class_balance,
        "batch_size": batch_size,
        "select": select,
        "lr": lr,
        "schedule": schedule,
        "weight_decay": weight_decay,
        "augment": getattr(augment, "__qualname__", None) if augment else None,
        "device": device,
        "init": signature["init"],
        "appended_only": appended_only,
        "seconds": saved_seconds + time.perf_counter() - start,
        **{k: v for k, v in best_row.items() if k not in ("epoch", "lr")},  # the row's lr is the schedule's then
        "history": history,
    }
    if out is not None:
        save_checkpoint(out, model, metrics)
        plot_curve(history, curve or Path(out).with_suffix(".png"), f"{arch}, seed {seed}", best_epoch)
        if state is not None and state.exists():
            state.unlink()  # the checkpoint holds what it was kept for
    elif curve is not None:
        plot_curve(history, curve, f"{arch}, seed {seed}", best_epoch)
    return TrainResult(model, history, metrics)
