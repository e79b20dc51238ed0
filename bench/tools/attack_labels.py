"""Attack the labelled conflicts of a dataset: the share an independent search proves feasible (fake labels).

Each conflict of each record gets `bench/bench_verification.py`'s attack: 40 global and 20 local restarts from
another seed than any verification's, LM from each one-smaller subset's solution, every held block's grasp
turned, and the conflict grown keyframe by keyframe with redraws from another seed. A conflict the attack solves is
fake, proven by values that pass the criterion. `--unsettled-in OTHER` attacks only the records whose plans
OTHER (the same NLPs labelled another way) skipped as unsettled: what a change to the labeller newly settles.

    python bench/tools/attack_labels.py DATA_DIR [--unsettled-in OTHER_DIR] [--partial] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/, for bench_verification

from bench_verification import attack

from gnn.dataset import load_dataset, read_manifest
from manip_factors.builder import LABEL_SOLVER, build_nlp
from manip_factors.generate import random_problem


def unsettled_seeds(folder: str | Path) -> set[int]:
    """The seeds a dataset skipped as unsettled (its manifest's skip list)."""
    manifest = read_manifest(folder)
    return {
        int(skip["seed"])
        for shard in manifest["shards"].values()
        for skip in shard["skipped"]
        if skip["error"] == "UnsettledConflictError"
    }


def run(folder: str, only: set[int] | None, partial: bool) -> dict[str, Any]:
    records = load_dataset(folder, allow_partial=partial)
    setting = records[0].meta["setting"] if records else None
    rows = []
    for record in records:
        seed = int(record.meta["seed"])
        if not record.conflicts or (only is not None and seed not in only):
            continue
        nlp = build_nlp(*random_problem(record.meta["setting"], seed), config=LABEL_SOLVER)
        for conflict in record.conflicts:
            keys = frozenset(nlp.keys[i] for i in conflict)
            start = time.perf_counter()
            fake = attack(nlp, keys)
            rows.append({"seed": seed, "size": len(keys), "fake": fake, "seconds": time.perf_counter() - start})
            print(f"[{seed}] {len(keys)} variables: {'FAKE' if fake else 'holds'}", file=sys.stderr, flush=True)
    fakes = sum(r["fake"] for r in rows)
    return {"folder": folder, "setting": setting, "conflicts": len(rows), "fakes": fakes, "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="a dataset folder (fnlp generate)")
    ap.add_argument(
        "--unsettled-in", metavar="OTHER", help="only the plans this labelling of the same NLPs left unsettled"
    )
    ap.add_argument("--partial", action="store_true", help="read the finished shards of a dataset still being labelled")
    ap.add_argument("--json", action="store_true", help="print the result as JSON (rows included)")
    args = ap.parse_args()
    only = unsettled_seeds(args.unsettled_in) if args.unsettled_in else None
    out = run(args.data, only, args.partial)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{out['setting']}: {out['conflicts']} conflicts attacked, {out['fakes']} proved feasible")


if __name__ == "__main__":
    main()
