"""Labelling cost of the Expert with the plan's restarts first or only when no prefix is infeasible, in one process.

Both screen the whole plan with one LM run. The baseline (whole-first) then gives it its
restarts before reducing, as for a general reducer; prefix-first lets an infeasible prefix
stand for the plan and restarts it only if no prefix is infeasible. Each NLP is labelled by both,
in alternating order so drifts of this shared machine's load fall on both alike. Reports
seconds and solves per NLP, their ratios, and whether the two give the same conflicts.

    python bench/bench_label_speed.py [--settings train robots] [--n 8] [--seed 4000000] [--json]
"""

from __future__ import annotations

import argparse
import json

from manip_factors.datagen import PAPER_SETTINGS, label_problem

VARIANTS = {"whole_first": True, "prefix_first": False}


def compare(setting: str, n: int, seed: int, max_conflicts: int) -> dict:
    """Both variants on NLPs seed..seed+n-1 of `setting`."""
    totals = {v: {"seconds": 0.0, "solves": 0} for v in VARIANTS}
    same = 0
    for i in range(n):
        order = list(VARIANTS) if i % 2 == 0 else list(VARIANTS)[::-1]
        runs = {v: label_problem(setting, seed + i, max_conflicts, whole_first=VARIANTS[v]) for v in order}
        for v, record in runs.items():
            totals[v]["seconds"] += record.meta["seconds"]  # labelling only, as `fnlp generate` counts it
            totals[v]["solves"] += record.meta["solves"]
        same += runs["whole_first"].conflicts == runs["prefix_first"].conflicts
    base, new = totals["whole_first"], totals["prefix_first"]
    return {
        "setting": setting, "n": n, "seed": seed, "max_conflicts": max_conflicts,
        **{f"{v}_s_per_nlp": totals[v]["seconds"] / n for v in VARIANTS},
        **{f"{v}_solves_per_nlp": totals[v]["solves"] / n for v in VARIANTS},
        "speedup": base["seconds"] / new["seconds"], "same_conflicts": same,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="*", default=list(PAPER_SETTINGS))
    ap.add_argument("--n", type=int, default=8, help="NLPs per setting")
    ap.add_argument("--seed", type=int, default=4000000, help="NLP i uses seed + i")
    ap.add_argument("--max-conflicts", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [compare(s, args.n, args.seed, args.max_conflicts) for s in args.settings]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'setting':8} {'n':>3} {'whole-first s/NLP':>17} {'prefix-first s/NLP':>18} {'speed-up':>8} "
          f"{'solves/NLP':>13} same")
    for r in rows:
        print(f"{r['setting']:8} {r['n']:3d} {r['whole_first_s_per_nlp']:17.2f} {r['prefix_first_s_per_nlp']:18.2f} "
              f"{r['speedup']:7.2f}x {r['whole_first_solves_per_nlp']:6.1f}->{r['prefix_first_solves_per_nlp']:<5.1f} "
              f"{r['same_conflicts']}/{r['n']}")


if __name__ == "__main__":
    main()
