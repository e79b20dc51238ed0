"""How much verification does a returned conflict need? Extraction under verification variants, each conflict attacked.

Every conflict an extractor returns must first fail the config's verification (`SolverConfig.verify.restarts`,
`verify.restarts_large`, `verify.starts`, and the domain's search `verify.search`): most of a method's
seconds.
On fresh plans of each setting this runs `find_conflicts(method="gnn")` and the Oracle (one Solve and one
Reduce on the conflict the first variant found) under each variant of the manipulation solver's
verification, then attacks every distinct conflict returned with a search stronger than any variant's:

- LM with 40 global restarts and 20 local ones from another seed (`bench/bench_labels.py`'s `fake`), and
  LM started from a fresh solution of each one-smaller subset;
- every held block's grasp turned to its other faces (`manip_factors.restarts.grasp_turns`);
- the conflict grown keyframe by keyframe (`manip_factors.search.keyframe_search`, its redraws from another seed);
- a whole-plan solution that some variant found (checked against the criterion on every constraint): on a
  feasible plan every conflict is fake.

A conflict the attack solves is *fake*, proven by a solution that passes the criterion. Reports per variant
the conflicts, the fakes, and seconds per conflict (all and verification alone) for both methods.

    python bench/bench_verification.py --settings train blocks robots actions --n 15 --seed 9100000 --json
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path
from typing import Any

import gtsam

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_labels import fake

from gtsam_fnlp import FactoredNLP, find_conflicts
from gtsam_fnlp.batch import BatchCache
from gtsam_fnlp.errors import UnsettledConflictError
from gtsam_fnlp.registry import default_oracle
from gtsam_fnlp.solver import solve_component
from manip_factors.builder import SOLVER, build_nlp
from manip_factors.generate import random_problem
from manip_factors.restarts import grasp_turns
from manip_factors.search import grown_search, keyframe_search


def merged(*changes: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Changes of `SolverConfig.replace` by concern, one after the other: a later one wins field by field."""
    out: dict[str, dict[str, Any]] = {}
    for change in changes:
        for concern, fields in change.items():
            out[concern] = {**out.get(concern, {}), **fields}
    return out


NO_SEARCHES: dict[str, Any] = {"policy": {"search_on_refutation": False}, "verify": {"search": None}}
# name -> changes of manip_factors.builder.SOLVER, by concern (`SolverConfig.replace`)
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    # no search but on unsettled sets, and fewer global restarts, or the grasp turns alone
    "global_4_12": merged(NO_SEARCHES, {"verify": {"restarts": 4, "restarts_large": 12}}),
    "global_0_12": merged(NO_SEARCHES, {"verify": {"restarts": 0, "restarts_large": 12}}),
    "turns_only": merged(NO_SEARCHES, {"verify": {"restarts": 0, "restarts_large": 0}}),
    "no_early_search": {"policy": {"search_on_refutation": False}},  # the domain's search only on a set left unsettled
    "no_verify_search": {"verify": {"search": None}},  # 12 / 40 restarts and the grasp turns, no search
    "grown_verify_search": {"verify": {"search": grown_search}},  # the keyframe search without its redraws
    "no_searches": NO_SEARCHES,  # the search only on unsettled sets
    "search_4_12": {"verify": {"restarts": 4, "restarts_large": 12}},  # with the search, fewer restarts
    "search_no_turns": {"verify": {"starts": None}},  # the search, the restarts, no grasp turns from the warm start
    "search_only": {"verify": {"restarts": 0, "restarts_large": 0}},  # the search and grasp turns alone
    # the whole-plan and unsettled searches never return to an earlier keyframe (`keyframe_search` without backtracks)
    "greedy_search": {"policy": {"search": keyframe_search}},
    # verification starts under a restart's cap of 30 iterations, not the first run's 100
    "short_verification": {"lm": {"verify_iterations": 30}},
    # every restart may run as long as the first run, not only the verification starts
    "cap_100": {"lm": {"restart_iterations": 100}},
    "cap_100_search_4_12": {"lm": {"restart_iterations": 100}, "verify": {"restarts": 4, "restarts_large": 12}},
}
SETTINGS = ("train", "blocks", "robots", "actions")
ATTACK_SEED = 777  # bench_labels.py's CHECK seed


def attack(nlp: FactoredNLP, conflict: frozenset[int]) -> bool:
    """True when the strong search of the module's doc proves G[conflict] feasible."""
    keys = sorted(conflict)
    if fake(nlp, conflict, local=True):
        return True
    one_run = nlp.config.replace(restarts={"count": 0})
    for start in grasp_turns(nlp, keys):
        full = gtsam.Values(nlp.values)
        full.update(start)
        if solve_component(nlp, keys, one_run, full).feasible:
            return True

    def solve(subset: list[int] | tuple[int, ...], start: gtsam.Values, fresh: bool = False) -> gtsam.Values | None:
        result = solve_component(nlp, sorted(subset), one_run, start)
        return result.values if result.feasible else None

    attacker = copy.copy(nlp)  # the search's redraws from another seed than any verification's
    attacker.config = nlp.config.replace(seed=ATTACK_SEED)
    return keyframe_search(attacker, keys, solve)


def configured(nlp: FactoredNLP, variant: str) -> FactoredNLP:
    """The same plan (its features shared) solved under a variant of `SOLVER`, with batches of its own to build."""
    other = copy.copy(nlp)
    other.config = SOLVER.replace(**VARIANTS[variant])
    other._batches = BatchCache()
    return other


def _extract(nlp: FactoredNLP, method: str, options: dict[str, Any]) -> dict[str, Any]:
    """One conflict by `method` with a fresh oracle: the conflict (or None), seconds, verification seconds, solves,
    and for a plan answered feasible whether its witness passes the criterion on every constraint."""
    oracle = default_oracle(nlp)
    start = time.perf_counter()
    try:
        found = find_conflicts(nlp, method=method, oracle=oracle, max_conflicts=1, **options)
        conflict = frozenset(found[0].variables) if len(found) else None
        outcome = "conflict" if conflict else "feasible"
    except UnsettledConflictError:
        conflict, outcome = None, "unsettled"
    seconds = time.perf_counter() - start
    witness = oracle.witness(nlp.keys) if outcome == "feasible" else None
    return {
        "conflict": conflict,
        "outcome": outcome,
        "seconds": seconds,
        "verify_seconds": oracle.verify_seconds,
        "solves": oracle.solves,
        "witnessed": witness is not None and solves_whole(nlp, witness),
    }


def solves_whole(nlp: FactoredNLP, values: gtsam.Values) -> bool:
    """The criterion's verdict on every constraint of the plan at `values`."""
    return nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), values).feasible


def run(settings: list[str], n: int, seed: int, variants: list[str]) -> dict[str, Any]:
    """Every variant on plans seed..seed+n-1 of each setting; GNN features' cost is the same for all and left out."""
    rows: list[dict[str, Any]] = []
    for setting in settings:
        for i in range(n):
            scene, actions = random_problem(setting, seed + i)
            base = build_nlp(scene, actions)
            if base.solve().feasible:
                continue
            row: dict[str, Any] = {"setting": setting, "seed": seed + i, "variables": len(base)}
            for variant in variants[i % len(variants) :] + variants[: i % len(variants)]:
                nlp = configured(base, variant)
                row[variant] = {"gnn": _extract(nlp, "gnn", {})}
            label = row[variants[0]]["gnn"]["conflict"]
            for variant in variants:
                nlp = configured(base, variant)
                if label is not None:
                    row[variant]["oracle"] = _extract(nlp, "oracle", {"label": sorted(label), "reduce": "deletion"})
            # A plan some variant solved whole, its witness checked, is feasible: every conflict found on it is fake.
            row["witnessed"] = any(row[v]["gnn"]["witnessed"] for v in variants)
            attacked: dict[frozenset[int], bool] = {}
            for variant in variants:
                for result in row[variant].values():
                    c = result["conflict"]
                    if c is not None and c not in attacked:
                        attacked[c] = row["witnessed"] or attack(base, c)
                    result["fake"] = attacked.get(c, False) if c is not None else False
                    result["conflict"] = sorted(c) if c is not None else None
            rows.append(row)
            print(
                f"[{setting} {i + 1}/{n}] seed {seed + i}: "
                + ", ".join(
                    f"{v} {row[v]['gnn']['outcome']}{' FAKE' if row[v]['gnn']['fake'] else ''} {row[v]['gnn']['seconds']:.2f} s"
                    for v in variants
                ),
                file=sys.stderr,
                flush=True,
            )
    return {"settings": settings, "n": n, "seed": seed, "summary": summarise(rows, variants), "rows": rows}


def summarise(rows: list[dict[str, Any]], variants: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for variant in variants:
        out[variant] = {}
        for method in ("gnn", "oracle"):
            results = [r[variant][method] for r in rows if method in r[variant]]
            conflicts = [x for x in results if x["conflict"] is not None]
            seconds = sum(x["seconds"] for x in results)
            out[variant][method] = {
                "plans": len(results),
                "conflicts": len(conflicts),
                "fakes": sum(x["fake"] for x in conflicts),
                "unsettled": sum(x["outcome"] == "unsettled" for x in results),
                "seconds": seconds,
                "verify_seconds": sum(x["verify_seconds"] for x in results),
                "seconds_per_conflict": seconds / len(conflicts) if conflicts else None,
                "solves": sum(x["solves"] for x in results),
            }
    return out


def report(out: dict[str, Any]) -> str:
    lines = [
        "| variant | method | conflicts | fakes | unsettled | s per conflict | of it verification | solves |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for variant, methods in out["summary"].items():
        for method, s in methods.items():
            per = f"{s['seconds_per_conflict']:.2f}" if s["seconds_per_conflict"] else "-"
            share = f"{s['verify_seconds'] / s['seconds']:.0%}" if s["seconds"] else "-"
            lines.append(
                f"| {variant} | {method} | {s['conflicts']} | {s['fakes']} | {s['unsettled']} | {per} | "
                f"{share} | {s['solves']} |"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    ap.add_argument("--n", type=int, default=15, help="plans per setting (the feasible ones are skipped)")
    ap.add_argument("--seed", type=int, default=9100000, help="plan i uses seed + i")
    ap.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--json", metavar="PATH", help="also write the rows and the summary to PATH")
    args = ap.parse_args()
    out = run(args.settings, args.n, args.seed, args.variants)
    print(report(out))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
