"""`fnlp train`, `fnlp ensemble` and `fnlp evaluate`: plugged into the core CLI through the `gtsam_fnlp.cli` entry points.

Datasets are read with `gnn.dataset.load_dataset(dir)` (imported when a command runs).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from gtsam_fnlp.cli import (
    emit,
    log,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    unit_interval,
)
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.records import GraphRecord

DEFAULT_MODEL = Path(__file__).parent / "models" / "gnn_train.pt"


def load_records(dirs: list[str], partial: bool = False) -> list[GraphRecord]:
    """All records of the datasets in `dirs`, in order; with `partial`, the finished shards of unfinished ones."""
    from gnn.dataset import load_dataset

    records: list[GraphRecord] = []
    for d in dirs:
        records.extend(load_dataset(d, allow_partial=partial))
    if not records:
        raise FnlpError(f"no records in {', '.join(dirs)}")
    return records


def _percent(x: float | None) -> str:
    return "—" if x is None or math.isnan(x) else f"{100 * x:.1f}"


def parse_config(items: list[str]) -> dict[str, Any]:
    """`KEY=VALUE` pairs into a config dict; values read as JSON (numbers, true/false), else kept as text."""
    config: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise FnlpError(f"--config expects KEY=VALUE, got {item!r}")
        try:
            config[key] = json.loads(value)
        except json.JSONDecodeError:
            config[key] = value
    return config


def _cmd_train(args: argparse.Namespace) -> int:
    import torch

    from gnn.resume import state_path
    from gnn.train import train

    if not 0.0 <= args.class_balance <= 1.0:  # before the records load (minutes), not in `class_weights` after them
        raise FnlpError(
            f"--class-balance must lie in [0, 1] (1: balanced, 0: no class weights), got {args.class_balance}"
        )
    if args.threads:
        torch.set_num_threads(args.threads)
    records = load_records(args.data, args.partial)
    log(f"training {args.arch} on {len(records)} records from {', '.join(args.data)}")
    augment = None
    if args.augment:
        from gnn.train import augmenter

        if args.arch != "gnn":  # the baselines also read the scene and entities from meta, which it does not move
            raise FnlpError("--augment moves z⁰ only, which only the GNN reads alone; train the baselines without it")
        augment = augmenter(records)
    init = None
    if args.init:
        from gnn.warm import load_init

        init = load_init(args.init, args.init_member)
        log(f"starting from {args.init}" + (f", member {args.init_member}" if args.init_member is not None else ""))
    elif args.init_member is not None or args.appended_only:
        raise FnlpError("--init-member and --appended-only need --init")
    state = state_path(args.out)
    if state.exists() and not args.fresh:
        log(f"resuming from {state} (--fresh starts over)")
    try:
        result = train(
            records,
            args.arch,
            args.epochs,
            args.seed,
            config=parse_config(args.config),
            batch_size=args.batch_size,
            lr=args.lr,
            weight_decay=args.weight_decay,
            val_fraction=args.val_fraction,
            patience=args.patience,
            select=args.select,
            out=args.out,
            progress=True,
            device=args.device,
            augment=augment,
            class_balance=args.class_balance,
            schedule=args.schedule,
            resume=not args.fresh,
            init=init,
            appended_only=args.appended_only,
        )
    except KeyboardInterrupt:
        if state.exists():
            log(f"interrupted; the finished epochs are in {state}: the same command resumes from there")
        raise
    m = {k: v for k, v in result.metrics.items() if k != "history"}
    doc = {"model": str(args.out), "curve": str(Path(args.out).with_suffix(".png")), **m}
    text = (
        f"{args.arch}: best epoch {m['best_epoch']}/{m['epochs_run']}, validation accuracy "
        f"(feasible {_percent(m.get('val_acc_feasible'))}, infeasible {_percent(m.get('val_acc_infeasible'))}) "
        f"→ {args.out}"
    )
    emit(args, doc, text)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from gnn.evaluate import evaluate, oracle_is_minimal
    from gnn.predict import load_model

    paths = args.model or [str(DEFAULT_MODEL)]
    if not args.model and not DEFAULT_MODEL.exists():
        raise FnlpError(f"no --model given and no shipped model at {DEFAULT_MODEL}")
    records = load_records([args.data], args.partial)
    oracle = oracle_is_minimal() if args.check_minimal else None
    doc: dict[str, Any] = {}
    for path in paths:
        model = load_model(path)
        arch = getattr(model, "member_arch", model.arch)  # an ensemble of GNNs answers as "gnn", the key
        key = arch if arch not in doc else f"{arch}:{path}"
        log(f"evaluating {key} ({path}) on {len(records)} records")
        doc[key] = evaluate(model, records, args.delta, oracle, args.rounds)
    width = max(10, *(len(key) for key in doc))  # a long key (`gnn:PATH`) widens the first column
    lines = [
        f"{'':{width}} {'acc feas':>9} {'acc infeas':>10} {'found':>7} {'minimal':>8} {'AUC':>6} {'best min(acc) @ δ':>17}"
    ]
    for key, r in doc.items():
        cells = (r["acc_feasible"], r["acc_infeasible"], r["found_ratio"], r["minimal_ratio"], r["auc"])
        best = r["best_threshold"]
        balanced = (
            "—"
            if best is None
            else (f"{_percent(min(best['acc_feasible'], best['acc_infeasible']))} @ {best['delta']:.2f}")
        )
        lines.append(
            f"{key:{width}} "
            + " ".join(f"{_percent(c):>{w}}" for c, w in zip(cells, (9, 10, 7, 8, 6)))
            + f" {balanced:>17}"
        )
    emit(args, doc, "\n".join(lines))
    return 0


def _cmd_ensemble(args: argparse.Namespace) -> int:
    from gnn.checkpoint import save_ensemble
    from gnn.train import plot_checkpoint

    reference = None
    if args.reference_data:
        from gnn.model import median_diameter

        reference = median_diameter(load_records(args.reference_data))
    model = save_ensemble(args.out, args.model, reference_diameter=reference)
    curve = Path(args.out).with_suffix(".png")
    plot_checkpoint(args.out, curve)
    doc = {"model": str(args.out), "members": args.model, "member_arch": model.member_arch, "curve": str(curve)}
    if reference is not None:
        doc["reference_diameter"] = reference
    emit(
        args, doc, f"an ensemble of {len(args.model)} {model.member_arch} models → {args.out}\ntraining curves: {curve}"
    )
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `train`, `ensemble` and `evaluate` (the `gtsam_fnlp.cli` entry-point hook)."""
    p = subparsers.add_parser("train", help="train the GNN or a baseline on labelled datasets")
    p.add_argument("--data", nargs="+", required=True, metavar="DIR", help="dataset folders (fnlp generate)")
    p.add_argument(
        "--out",
        required=True,
        metavar="MODEL",
        help="checkpoint to write (curve PNG beside it); MODEL.state holds the finished epochs until then",
    )
    p.add_argument(
        "--arch",
        choices=("gnn", "mlp", "mlp_seq"),
        default="gnn",
        help="the GNN, or a baseline: an MLP on each variable, or on the plan's sequence",
    )
    p.add_argument("--epochs", type=positive_int, default=50, help="epochs at most")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the split, the weights and the batches")
    p.add_argument("--batch-size", type=positive_int, default=32, help="graphs per optimiser step")
    p.add_argument("--lr", type=positive_float, default=1e-3, help="learning rate")
    p.add_argument(
        "--weight-decay", type=non_negative_float, default=0.0, help="AdamW's decoupled weight decay (0: plain Adam)"
    )
    p.add_argument("--val-fraction", type=unit_interval, default=0.1, help="share of the records held out to validate")
    p.add_argument(
        "--patience", type=positive_int, default=10, help="epochs without a better validation score before stopping"
    )
    p.add_argument(
        "--select",
        choices=("loss", "accuracy", "auc"),
        default="loss",
        help="validation score that picks the epoch: weighted BCE, the mean of the two accuracies, or the AUC",
    )
    p.add_argument(
        "--schedule",
        choices=("constant", "cosine"),
        default="constant",
        help="learning rate: constant, or cosine from --lr to 0 over --epochs",
    )
    p.add_argument(
        "--fresh",
        action="store_true",
        help="discard the state an interrupted run left beside --out (MODEL.state) instead of resuming it",
    )
    p.add_argument(
        "--config",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="model size, repeatable: for the GNN rounds (K), hidden (n_z), message (n_mu), width",
    )
    p.add_argument(
        "--class-balance",
        type=float,
        default=1.0,
        metavar="B",
        help="class weights (n / 2 n_c)^B of the loss: 1 balanced, 0 none",
    )
    p.add_argument(
        "--augment",
        action="store_true",
        help="redraw each training record by its domain's feasibility-keeping augmentation (GNN only)",
    )
    p.add_argument(
        "--init",
        metavar="MODEL",
        help="start from this trained GNN's weights and config (GNN only); z⁰ columns that MODEL "
        "lacks enter with zero weight, so epoch 0 answers as MODEL does",
    )
    p.add_argument(
        "--init-member", type=non_negative_int, metavar="N", help="with an ensemble --init: the member to start from"
    )
    p.add_argument(
        "--appended-only",
        action="store_true",
        help="with --init: train only the encoder's weights of the z⁰ columns that MODEL lacks",
    )
    p.add_argument("--threads", type=non_negative_int, default=0, help="torch CPU threads (0: torch's default)")
    p.add_argument("--device", default="cpu", help="torch device to train on (cpu, cuda)")
    p.add_argument("--partial", action="store_true", help="use the finished shards of a dataset still being generated")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_train)

    p = subparsers.add_parser("ensemble", help="one checkpoint that averages the logits of trained models")
    p.add_argument(
        "--model",
        action="append",
        required=True,
        metavar="MODEL",
        help="a member checkpoint (repeatable): one architecture, one vocabulary, one class weighting",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="MODEL",
        help="the ensemble checkpoint to write (the members' training curves PNG beside it)",
    )
    p.add_argument(
        "--reference-data",
        nargs="+",
        metavar="DIR",
        help="the members' training folders: their graphs' median diameter becomes every GNN member's "
        "reference_diameter, so K scales at inference with a graph's diameter (for members "
        "whose checkpoint has none)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_ensemble)

    p = subparsers.add_parser("evaluate", help="Tables I–II (accuracy, found/minimal subgraphs) of trained models")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset folder (fnlp generate)")
    p.add_argument(
        "--model", action="append", metavar="MODEL", help="a checkpoint (repeatable); default: the shipped GNN"
    )
    p.add_argument("--delta", type=unit_interval, default=0.5, help="threshold δ on p(feasible)")
    p.add_argument(
        "--rounds",
        type=positive_int,
        default=None,
        help="message-passing rounds for every graph (default: the model's K, grown with a graph's "
        "diameter where the model stores a reference diameter)",
    )
    p.add_argument("--partial", action="store_true", help="use the finished shards of a dataset still being generated")
    p.add_argument(
        "--check-minimal",
        action="store_true",
        help="verify predicted subgraphs that hold no labelled conflict with the oracle (slow)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_evaluate)
