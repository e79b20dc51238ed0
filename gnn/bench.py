"""`fnlp bench`: Table III — NLPs solved and seconds to find one minimal conflict, per method.

On the infeasible NLPs of a dataset (each rebuilt from its record's builder spec through the
core's `gtsam_fnlp.io` registry, so gnn/ stays domain-free), every method finds one minimal
conflict with a fresh oracle; solves and seconds are summed and normalised by gnn-g1, as in
the paper. "oracle" is the lower bound: one Solve and one Reduce on the first labelled conflict.
Methods are named as everywhere (`gnn.presets`): deletion, quickxplain, expert, gnn-g1, gnn-e, gnn,
oracle, and a GNN method with options, ``gnn[reduce=quickxplain,narrow=false]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gnn.presets import is_gnn, method_spec
from gtsam_fnlp.errors import FnlpError, UnsettledConflictError
from gtsam_fnlp.io import rebuild_record
from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.records import GraphRecord
from gtsam_fnlp.registry import method_needs, split_methods

# the methods a user needs; any other is options of a GNN method, "gnn[reduce=expert,narrow=false]" (gnn_method)
METHODS = ("deletion", "quickxplain", "expert", "gnn-g1", "gnn-e", "gnn", "oracle")
DEFAULT_METHODS = ",".join(METHODS)
BASE = "gnn-g1"  # what the relative columns divide by, as the paper's Table III


def method_call(spec: str, record: GraphRecord, nlp: FactoredNLP, model: Any) -> tuple[str, dict[str, Any]]:
    """`find_conflicts`' method and options for one bench method on one record: the GNN's model, the Oracle's label.

    The Oracle reduces its label with the deletion filter unless told otherwise: on a minimal set, one solve
    per variable, the lower bound.
    """
    method, options = method_spec(spec)
    if is_gnn(method):
        options.setdefault("model", model)  # the spec's own model=, else the one bench loaded
    if method == "oracle":
        options = {"reduce": "deletion", **options, "label": [nlp.keys[i] for i in record.conflicts[0]]}
    return method, options


def checked_methods(specs: Sequence[str]) -> dict[str, str]:
    """Each bench method spec -> its `find_conflicts` method; a one-line `FnlpError` for one bench cannot run."""
    names = {}
    for spec in specs:
        name, _ = method_spec(spec)
        needs = method_needs(name)
        if needs and name != "oracle":
            raise FnlpError(f"bench method {spec!r} needs {needs}, which a dataset does not give")
        names[spec] = name
    return names


def method_list(text: str) -> list[str]:
    """`--methods`: the comma-separated method specs, each checked at once, so that a wrong one is a usage error."""
    specs = split_methods(text)
    try:
        checked_methods(specs)
    except FnlpError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return specs


def model_labels(methods: Sequence[str], models: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(row label, method spec, model) per run: with several models each GNN method runs once per model,
    labelled `METHOD@NAME`; the other methods run once."""
    runs: list[tuple[str, str, Any]] = []
    for label, name in checked_methods(methods).items():
        if not is_gnn(name):
            runs.append((label, label, None))
        elif len(models) <= 1:
            runs.append((label, label, next(iter(models.values()), None)))
        else:
            runs.extend((f"{label}@{model_name}", label, model) for model_name, model in models.items())
    return runs


def _prepared(runs: list[tuple[str, str, Any]], nlp: FactoredNLP) -> tuple[list[tuple[str, str, Any]], float]:
    """The runs with each GNN method's model loaded and warmed up on `nlp`, and the seconds that took.

    Loading (torch's import, the checkpoint, the first forward pass) is a once-per-process cost that
    would otherwise fall inside the first GNN method's first extraction; it is reported apart.
    """
    if not any(is_gnn(method_spec(m)[0]) for _, m, _ in runs):
        return runs, 0.0
    from gnn.method import prepare_model

    loaded: dict[Any, Any] = {}  # the model as given (a path, a module or None: the shipped one) -> the warmed module
    seconds = 0.0
    for _, method_label, model in runs:
        if is_gnn(method_spec(method_label)[0]) and model not in loaded:
            loaded[model], took = prepare_model(model, nlp)
            seconds += took
    return [(label, m, loaded.get(model, model)) for label, m, model in runs], seconds


def run_bench(
    records: Sequence[GraphRecord],
    methods: Sequence[str],
    model: Any = None,
    progress: bool = True,
    models: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Per method: summed solves and seconds over the infeasible records, and per-NLP rows.

    A GNN method pays for what it reads: the solves and seconds of the plan's z⁰ reach column
    (`nlp.meta["feature_cost"]`, the small NLPs solved when the plan is built) are in its sums.

    The sums skip the records that some method proved feasible (a certificate: their label is wrong);
    `proven_feasible` lists their seeds, and every record keeps its row.

    `models` (name -> checkpoint or module) A/Bs several models on the same NLPs in one process: the GNN
    methods run once per model (`gnn-g1@NAME`), the others once; the first model's gnn-g1 is the base.
    """
    from tqdm import tqdm

    from gtsam_fnlp.registry import default_oracle, find_conflicts

    if models is not None and model is not None:
        raise FnlpError("give run_bench either model or models, not both")
    runs = model_labels(methods, models if models is not None else {"model": model})
    infeasible = [r for r in records if r.conflicts]
    if not infeasible:
        raise FnlpError("the dataset holds no infeasible NLP to benchmark on")
    runs, model_seconds = _prepared(runs, rebuild_record(infeasible[0]))
    rows: list[dict[str, Any]] = []
    for record in tqdm(infeasible, desc="bench", unit="NLP", disable=not progress, file=sys.stderr):
        nlp = rebuild_record(record)
        feature_cost = nlp.meta.get("feature_cost", {})  # charged to every method that reads z⁰
        row: dict[str, Any] = {"variables": len(nlp), "seed": record.meta.get("seed"), "feature_cost": feature_cost}
        for label, method_label, run_model in runs:
            method, options = method_call(method_label, record, nlp, run_model)
            oracle = default_oracle(nlp)  # held here, so that a failure's solves count too
            start = time.perf_counter()
            certified = False  # the method proved the whole NLP feasible: its infeasible label is wrong
            try:
                count = len(find_conflicts(nlp, method=method, oracle=oracle, **options))
                if method == "oracle" and count == 0:  # the label was solved feasible: a certificate, not a miss of LM
                    print(
                        f"bench: oracle on NLP {record.meta.get('seed')}: the labelled conflict was solved "
                        "feasible (the label is wrong)",
                        file=sys.stderr,
                    )
                elif count == 0:
                    certified = True
                    print(
                        f"bench: {label} on NLP {record.meta.get('seed')}: the whole NLP was solved feasible "
                        "(its infeasible label is wrong)",
                        file=sys.stderr,
                    )
            except UnsettledConflictError as err:  # counted as missed
                print(f"bench: {label} on NLP {record.meta.get('seed')}: {err}", file=sys.stderr)
                count = 0
            seconds, solves = time.perf_counter() - start, oracle.solves
            if is_gnn(method):  # z⁰'s reach column was solved for the GNN when the plan was built
                seconds += float(feature_cost.get("seconds", 0.0))
                solves += int(feature_cost.get("solves", 0))
            row[label] = {
                "solves": solves,
                "seconds": seconds,
                "found": count,
                "certified_feasible": certified,
                "verify_seconds": oracle.verify_seconds,
            }
        rows.append(row)
    # An NLP that any method solved feasible has a wrong label, whoever proved it: the sums leave it out for
    # every method, as a fake conflict returned fast there would otherwise count as a win.
    is_proven = [any(r[label]["certified_feasible"] for label, _, _ in runs) for r in rows]
    proven = [r for r, p in zip(rows, is_proven) if p]
    kept = [r for r, p in zip(rows, is_proven) if not p]
    summary = {}
    for label, _, _ in runs:
        summary[label] = {
            "solves": sum(r[label]["solves"] for r in kept),
            "seconds": sum(r[label]["seconds"] for r in kept),
            "verify_seconds": sum(r[label]["verify_seconds"] for r in kept),
            "missed": sum(r[label]["found"] == 0 for r in kept),
            "certified_feasible": sum(r[label]["certified_feasible"] for r in rows),
            "excluded": len(proven),
        }
    base = summary.get(next((label for label, m, _ in runs if m == BASE), ""))  # the first model's gnn-g1
    for s in summary.values():
        s["solves_rel"] = s["solves"] / base["solves"] if base and base["solves"] else None
        s["seconds_rel"] = s["seconds"] / base["seconds"] if base and base["seconds"] else None
    return {
        "nlps": len(kept),
        "methods": summary,
        "rows": rows,
        "model_seconds": model_seconds,
        "proven_feasible": [r["seed"] for r in proven],
    }


def plot(result: dict[str, Any], path: str | Path) -> None:
    """Solves and seconds per conflict against NLP size: per method, the median and quartiles at each size.

    NLP sizes are few and shared by many NLPs (a setting's plans differ in steps, not in shape), so a
    scatter of every NLP hides the methods under each other; each method's marks sit side by side instead.
    The NLPs left out of the sums (`proven_feasible`) are left out here too.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = list(result["methods"])
    proven = set(result.get("proven_feasible", ()))
    rows = [r for r in result["rows"] if r["seed"] not in proven]  # as in the sums
    sizes = sorted({r["variables"] for r in rows})
    gap = min((b - a for a, b in itertools.pairwise(sizes)), default=10)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for j, label in enumerate(methods):
        offset = (j - (len(methods) - 1) / 2) * 0.7 * gap / max(len(methods), 1)
        for ax, key in zip(axes, ("solves", "seconds")):
            xs, med, lo, hi = [], [], [], []
            for n in sizes:
                values = [r[label][key] for r in rows if r["variables"] == n and label in r]
                if values:
                    q1, q2, q3 = np.percentile(values, [25, 50, 75])
                    xs.append(n + offset), med.append(q2), lo.append(q2 - q1), hi.append(q3 - q2)
            ax.errorbar(xs, med, yerr=[lo, hi], fmt="o-", ms=4, lw=1, capsize=2, label=label)
    for ax, key in zip(axes, ("NLPs solved", "seconds")):
        ax.set_xlabel("variables in the NLP")
        ax.set_ylabel(f"{key} per conflict (median, quartiles)")
        ax.set_yscale("log")
        ax.set_xticks(sizes)
    axes[0].legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _cmd(args: argparse.Namespace) -> int:
    from gnn.dataset import load_dataset
    from gtsam_fnlp.cli import emit
    from gtsam_fnlp.files import atomic_write

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    records = load_dataset(args.data, allow_partial=args.partial)
    if args.limit:
        records = [r for r in records if r.conflicts][: args.limit]
    models = args.model or [None]  # None: the shipped model
    names = [Path(m).stem if m else "shipped" for m in models]
    if len(set(names)) < len(names):
        raise FnlpError(f"--model files must have distinct names to label their rows; got {names}")
    result = run_bench(records, args.methods, models=dict(zip(names, models)))
    if args.png:
        plot(result, args.png)
    if args.rows:  # beside --json's {method: ...} document, which stays the shape
        atomic_write(Path(args.rows), json.dumps(result["rows"], indent=1).encode())
    lines = [f"{result['nlps']} infeasible NLPs; relative to {BASE} (solves, seconds):"]
    if result["proven_feasible"]:
        lines[0] += (
            f" (and {len(result['proven_feasible'])} labelled infeasible that a method proved feasible, "
            f"left out of the sums: seeds {result['proven_feasible']})"
        )
    width = max(12, *(len(label) for label in result["methods"]))
    for label, s in result["methods"].items():
        rel = f"({s['solves_rel']:.2f}, {s['seconds_rel']:.2f})" if s["solves_rel"] is not None else ""
        missed = f"  missed {s['missed']}" if s["missed"] else ""
        if s["certified_feasible"]:
            missed += f"  proved {s['certified_feasible']} labelled-infeasible NLP(s) feasible"
        lines.append(f"{label:>{width}}: {s['solves']:6d} solves {s['seconds']:9.2f} s  {rel}{missed}")
    if result["model_seconds"]:  # stderr, so that --json's stdout stays one {method: ...} document
        print(
            f"bench: loading and warming up the model took {result['model_seconds']:.2f} s, once, before any "
            "method was timed",
            file=sys.stderr,
        )
    # the four keys; "missed": NLPs on which the method found no conflict and no certificate;
    # "certified_feasible": NLPs labelled infeasible that the method solved feasible (a wrong label);
    # "excluded": NLPs left out of every method's sums as some method solved them feasible
    # "verify_seconds": the part of "seconds" spent on the final conflict's verification restarts, which every
    # method pays once per conflict however it found it (docs/design.md, *Verify*)
    keys = (
        "solves",
        "seconds",
        "solves_rel",
        "seconds_rel",
        "missed",
        "certified_feasible",
        "excluded",
        "verify_seconds",
    )
    doc = {k: {kk: v[kk] for kk in keys} for k, v in result["methods"].items()}
    emit(args, doc, "\n".join(lines))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `fnlp bench`."""
    from gtsam_fnlp.cli import non_negative_int

    p = subparsers.add_parser("bench", help="Table III: NLPs solved and time to one minimal conflict, per method")
    p.add_argument("--data", required=True, metavar="DIR", help="a dataset folder (fnlp generate)")
    p.add_argument(
        "--model",
        action="append",
        default=None,
        help="GNN checkpoint (default: the shipped one); repeat it to A/B models on the same NLPs (rows METHOD@FILE-STEM)",
    )
    p.add_argument(
        "--methods",
        type=method_list,
        default=DEFAULT_METHODS,
        help=f"comma-separated, of: {', '.join(METHODS)}; a GNN method takes options, "
        "e.g. gnn[reduce=expert,calibrated=true] (gnn.method.gnn_method lists them)",
    )
    p.add_argument("--limit", type=non_negative_int, default=0, help="only the first N infeasible NLPs (0: all)")
    p.add_argument("--partial", action="store_true", help="use the finished shards of a dataset still being generated")
    p.add_argument("--png", default=None, help="also plot solves and time against NLP size")
    p.add_argument(
        "--rows",
        default=None,
        metavar="FILE",
        help="also write one JSON row per NLP (its seed, size, and each method's solves, seconds, found)",
    )
    p.add_argument(
        "--threads",
        type=non_negative_int,
        default=0,
        help="torch CPU threads (0: torch's default); the GNN scores each NLP on one thread whatever "
        "this says (gnn.predict.scores)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd)
