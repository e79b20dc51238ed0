"""What labelling a dataset cost, from its manifest: per folder NLPs, conflicts, solves and seconds per NLP.

    python bench/tools/dataset_stats.py DATA_DIR/*  [--json]

Reads only `manifest.json` (each shard's summed labelling solves and seconds, as `fnlp generate`
wrote them), so it works on a set still being generated. Seconds per NLP include the time spent
on skipped NLPs where the manifest records it (a manifest whose skips carry their seconds). The paper-size estimate scales each
setting's seconds per NLP to the paper's counts (4800 Train, 500 per evaluation setting) and
divides by the worker count given (an upper bound on the speed-up). Runs that logged their wall time
(the manifest's "runs") also give measured wall seconds per NLP tried, and from them the wall hours of the paper-size
commands (`PAPER_COMMANDS`: those sets and a held-out Train set of 500, `--n` counting NLPs tried).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from gnn.dataset import labelling_cost, read_manifest
from manip_factors.datagen import PAPER_COMMANDS, paper_size_hours


def stats(folder: str | Path) -> dict[str, Any]:
    m = read_manifest(folder)
    return {
        "folder": str(folder),
        "setting": m["params"]["setting"],
        "code_version": m.get("code_version"),
        **labelling_cost(m),
        "complete": m.get("complete", False),
    }


def wall_per_nlp(rows: list[dict[str, Any]], workers: int) -> dict[str, float]:
    """Measured wall seconds per NLP tried, per setting, over the folders whose timed runs all had `workers`
    workers (a set grown from an untimed one counts its timed runs only)."""
    timed: dict[str, tuple[float, int]] = {}
    for r in rows:
        if r["timed_nlps"] and r["workers"] == [workers]:
            wall, nlps = timed.get(r["setting"], (0.0, 0))
            timed[r["setting"]] = (wall + r["wall_seconds"], nlps + r["timed_nlps"])
    return {s: wall / nlps for s, (wall, nlps) in timed.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [stats(f) for f in args.folders]
    seconds: dict[str, float] = {}  # per setting, NLP-weighted over its folders
    for setting in {r["setting"] for r in rows}:
        mine = [r for r in rows if r["setting"] == setting and r["nlps"]]
        if mine:
            seconds[setting] = sum(r["label_s_per_nlp"] * r["nlps"] for r in mine) / sum(r["nlps"] for r in mine)
    hours = paper_size_hours(seconds)
    wall = wall_per_nlp(rows, args.workers)
    doc = {
        "sets": rows,
        "paper_size_worker_hours": hours,
        "paper_size_hours_on_workers": hours / args.workers,
        "workers": args.workers,
        "settings_measured": sorted(seconds),
        "wall_s_per_nlp_tried": wall,
        "paper_commands_wall_hours": paper_size_hours(wall, PAPER_COMMANDS)
        if set(wall) >= set(PAPER_COMMANDS)
        else None,
    }
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{'folder':34} {'NLPs':>5} {'skip':>4} {'feas':>4} {'confl':>5} {'solves/NLP':>10} {'s/NLP':>7}")
    for r in rows:
        print(
            f"{r['folder']:34} {r['nlps']:5d} {r['skipped']:4d} {r['feasible']:4d} {r['conflicts']:5d} "
            f"{r['solves_per_nlp']:10.1f} {r['label_s_per_nlp']:7.1f}"
        )
        total = r["kept_seconds"] + sum(e["seconds"] for e in r["skipped_by_error"].values())
        for error, e in sorted(r["skipped_by_error"].items()):
            print(
                f"{'':34}   skipped by {error}: {e['nlps']} NLPs, {e['seconds']:.0f} s "
                f"({100 * e['seconds'] / max(total, 1e-9):.0f} % of the folder's labelling time)"
            )
    print(
        f"paper-size sets ({', '.join(doc['settings_measured'])} measured): {hours:.1f} worker-hours, "
        f"{doc['paper_size_hours_on_workers']:.1f} h on {args.workers} workers"
    )
    for setting, rate in sorted(wall.items()):
        print(f"measured wall per NLP tried, {setting}: {rate:.3f} s")
    if doc["paper_commands_wall_hours"] is not None:
        print(
            f"the paper-size commands (docs/results.md) at these wall rates: {doc['paper_commands_wall_hours']:.2f} h"
        )


if __name__ == "__main__":
    main()
