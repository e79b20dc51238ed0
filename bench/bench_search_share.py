"""Alg. 1 with and without the search before a reduction of most of the plan, interleaved per plan in one process.

`guided_conflicts(search_share=0.5)` gives a set to reduce that holds more than half of the plan's variables to the
domain's search first; `search_share=None` reduces it as it is. On every plan of each setting that LM from the warm
start calls infeasible, `find_conflicts(method="gnn")` runs both ways, in alternating order, each with a fresh
oracle. Reports per setting the outcomes (conflict, feasible with a witness that passes the criterion on every
constraint, unsettled), whether both ways returned the same conflict, and the seconds and solves of each way.

    python bench/bench_search_share.py --settings train blocks robots actions --n 10 --seed 9900000 [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_verification import SETTINGS, _extract

from manip_factors.builder import build_nlp
from manip_factors.generate import random_problem

WAYS: dict[str, dict[str, Any]] = {"reduce": {"search_share": None}, "search_first": {}}


def run(settings: list[str], n: int, seed: int) -> dict[str, Any]:
    rows: list[dict[str, Any]] = []
    for setting in settings:
        for i in range(n):
            nlp = build_nlp(*random_problem(setting, seed + i))
            if nlp.solve().feasible:
                continue
            row: dict[str, Any] = {"setting": setting, "seed": seed + i, "variables": len(nlp)}
            order = list(WAYS) if i % 2 == 0 else list(reversed(WAYS))
            for way in order:
                result = _extract(nlp, "gnn", WAYS[way])
                result["conflict"] = sorted(result["conflict"]) if result["conflict"] is not None else None
                row[way] = result
            rows.append(row)
            print(
                f"[{setting} {i + 1}/{n}] seed {seed + i}: "
                + ", ".join(f"{w} {row[w]['outcome']} {row[w]['seconds']:.2f} s" for w in WAYS),
                file=sys.stderr,
                flush=True,
            )
    return {"settings": settings, "n": n, "seed": seed, "summary": summarise(rows), "rows": rows}


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for setting in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == setting]
        out[setting] = {
            "plans": len(mine),
            "same_conflict": sum(r["reduce"]["conflict"] == r["search_first"]["conflict"] for r in mine),
        }
        for way in WAYS:
            results = [r[way] for r in mine]
            out[setting][way] = {
                "conflicts": sum(x["outcome"] == "conflict" for x in results),
                "feasible": sum(x["outcome"] == "feasible" for x in results),
                "witnessed": sum(x["witnessed"] for x in results),
                "unsettled": sum(x["outcome"] == "unsettled" for x in results),
                "seconds": sum(x["seconds"] for x in results),
                "max_seconds": max(x["seconds"] for x in results),
                "solves": sum(x["solves"] for x in results),
            }
    return out


def report(out: dict[str, Any]) -> str:
    lines = [
        "| setting | plans | way | conflicts | feasible (witnessed) | unsettled | seconds (max) | solves | same conflict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for setting, s in out["summary"].items():
        for way in WAYS:
            w = s[way]
            lines.append(
                f"| {setting} | {s['plans']} | {way} | {w['conflicts']} | {w['feasible']} ({w['witnessed']}) | "
                f"{w['unsettled']} | {w['seconds']:.1f} ({w['max_seconds']:.1f}) | {w['solves']} | {s['same_conflict']} |"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    ap.add_argument(
        "--n", type=int, default=10, help="plans per setting (those LM solves from the warm start are skipped)"
    )
    ap.add_argument("--seed", type=int, default=9900000, help="plan i uses seed + i")
    ap.add_argument("--json", metavar="PATH", help="also write the rows and the summary to PATH")
    args = ap.parse_args()
    out = run(args.settings, args.n, args.seed)
    print(report(out))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
