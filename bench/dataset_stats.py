"""What labelling a dataset cost, from its manifest: per folder NLPs, conflicts, solves and seconds per NLP.

    python bench/dataset_stats.py data/r3/*  [--json]

Reads only `manifest.json` (each shard's summed labelling solves and seconds, as `fnlp generate`
wrote them), so it works on a set still being generated. The paper-size estimate scales each
setting's seconds per NLP to the paper's counts (4800 Train, 500 per evaluation setting) and
divides by the worker count given (an upper bound on the speed-up).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from gtsam_fnlp.dataset import read_manifest

PAPER_SIZE = {"train": 4800, "blocks": 500, "robots": 500, "actions": 500}


def stats(folder: str | Path) -> dict[str, Any]:
    m = read_manifest(folder)
    shards = list(m["shards"].values())
    n = sum(s["count"] - len(s["skipped"]) for s in shards)
    return {
        "folder": str(folder),
        "setting": m["params"]["setting"],
        "code_version": m.get("code_version"),
        "nlps": n,
        "feasible": sum(s["feasible"] for s in shards),
        "conflicts": sum(s["conflicts"] for s in shards),
        "solves_per_nlp": sum(s["solves"] for s in shards) / max(n, 1),
        "seconds_per_nlp": sum(s["seconds"] for s in shards) / max(n, 1),
        "complete": m.get("complete", False),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [stats(f) for f in args.folders]
    per_setting: dict[str, list[float]] = {}
    for r in rows:
        per_setting.setdefault(r["setting"], []).extend([r["seconds_per_nlp"]] * r["nlps"])
    hours = sum(PAPER_SIZE[s] * sum(v) / len(v) for s, v in per_setting.items() if s in PAPER_SIZE and v) / 3600
    doc = {"sets": rows, "paper_size_worker_hours": hours, "paper_size_hours_on_workers": hours / args.workers,
           "workers": args.workers, "settings_measured": sorted(s for s, v in per_setting.items() if v)}
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{'folder':34} {'NLPs':>5} {'feas':>4} {'confl':>5} {'solves/NLP':>10} {'s/NLP':>7}")
    for r in rows:
        print(f"{r['folder']:34} {r['nlps']:5d} {r['feasible']:4d} {r['conflicts']:5d} "
              f"{r['solves_per_nlp']:10.1f} {r['seconds_per_nlp']:7.1f}")
    print(f"paper-size sets ({', '.join(doc['settings_measured'])} measured): {hours:.1f} worker-hours, "
          f"{doc['paper_size_hours_on_workers']:.1f} h on {args.workers} workers")


if __name__ == "__main__":
    main()
