"""Two labellings of the same NLPs side by side: what more conflicts per NLP (or any other change) adds.

    python bench/tools/compare_labels.py DATA_DIR/train_test DATA_DIR/train_test_mc10 [--partial] [--json]

Matches records by seed. Per labelling: records, conflicts, infeasible variables and labelling
seconds on the shared seeds; B's extra solves per NLP, feasible and infeasible apart; then the NLPs whose per-variable labels differ, and whether each of
A's conflicts is among B's (a labelling with more conflicts should keep the first one it finds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from gnn.dataset import load_dataset
from gtsam_fnlp.records import GraphRecord


def by_seed(folder: str | Path, partial: bool) -> dict[int, GraphRecord]:
    return {int(r.meta["seed"]): r for r in load_dataset(folder, allow_partial=partial)}


def side(records: list[GraphRecord]) -> dict[str, Any]:
    return {
        "records": len(records),
        "infeasible_records": sum(bool(r.conflicts) for r in records),
        "conflicts": sum(len(r.conflicts) for r in records),
        "infeasible_variables": int(sum((r.labels == 0).sum() for r in records)),
        "seconds_per_record": float(np.mean([r.meta["seconds"] for r in records])) if records else None,
        "solves_per_record": float(np.mean([r.meta["solves"] for r in records])) if records else None,
    }


def compare(a: str | Path, b: str | Path, partial: bool = False) -> dict[str, Any]:
    ra, rb = by_seed(a, partial), by_seed(b, partial)
    shared = sorted(set(ra) & set(rb))
    changed = []
    for s in shared:
        x, y = ra[s], rb[s]
        if x.num_variables != y.num_variables:
            raise ValueError(
                f"seed {s}: {x.num_variables} variables in {a}, {y.num_variables} in {b}: not the same NLP"
            )
        if not np.array_equal(x.labels, y.labels):
            in_b = {frozenset(d) for d in y.conflicts}
            kept = [frozenset(c) in in_b for c in x.conflicts]
            changed.append(
                {
                    "seed": s,
                    "conflicts": [len(x.conflicts), len(y.conflicts)],
                    "infeasible_variables": [int((x.labels == 0).sum()), int((y.labels == 0).sum())],
                    "a_conflicts_in_b": kept,
                }
            )
    return {
        "a": str(a),
        "b": str(b),
        "shared": len(shared),
        "only_a": sorted(set(ra) - set(rb)),
        "only_b": sorted(set(rb) - set(ra)),
        "a_stats": side([ra[s] for s in shared]),
        "b_stats": side([rb[s] for s in shared]),
        "extra_solves": extra_solves([(ra[s], rb[s]) for s in shared]),
        "b_solves": sorted(
            int(r.meta["solves"]) for r in rb.values()
        ),  # every B record's, shared or not: the budget it needs
        "changed": changed,
    }


def extra_solves(pairs: list[tuple[GraphRecord, GraphRecord]]) -> dict[str, float | None]:
    """B's solves minus A's per shared NLP, on average over the NLPs A labels feasible and those it labels infeasible."""
    out: dict[str, float | None] = {}
    for verdict, feasible in (("feasible", True), ("infeasible", False)):
        deltas = [b.meta["solves"] - a.meta["solves"] for a, b in pairs if bool(a.meta["feasible"]) == feasible]
        out[verdict] = float(np.mean(deltas)) if deltas else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--partial", action="store_true", help="read sets still being generated")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    doc = compare(args.a, args.b, args.partial)
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{doc['shared']} shared seeds; only in A: {doc['only_a']}; only in B: {doc['only_b']}")
    for name in ("a", "b"):
        s = doc[f"{name}_stats"]
        print(
            f"{name.upper()} {doc[name]}: {s['infeasible_records']} infeasible, {s['conflicts']} conflicts, "
            f"{s['infeasible_variables']} infeasible variables, {s['solves_per_record']:.1f} solves and "
            f"{s['seconds_per_record']:.1f} s per NLP"
        )
    extra = {k: "-" if v is None else f"{v:+.1f}" for k, v in doc["extra_solves"].items()}
    print(
        f"B's solves minus A's per NLP: {extra['feasible']} where A is feasible, {extra['infeasible']} where infeasible"
    )
    most = doc["b_solves"][-1] if doc["b_solves"] else 0
    print(
        f"B's most solves for one NLP: {most}; {sum(n > 100 for n in doc['b_solves'])} of its NLPs need more than 100"
    )
    for c in doc["changed"]:
        print(
            f"  seed {c['seed']}: conflicts {c['conflicts'][0]} -> {c['conflicts'][1]}, infeasible variables "
            f"{c['infeasible_variables'][0]} -> {c['infeasible_variables'][1]}, A's conflicts in B: {c['a_conflicts_in_b']}"
        )
    print(f"{len(doc['changed'])} of {doc['shared']} NLPs labelled differently")


if __name__ == "__main__":
    main()
