"""How long may a restart run? Verification starts on returned conflicts, LM under each iteration cap.

On fresh plans that LM from the warm start calls infeasible, `find_conflicts(method="gnn")` returns one
conflict each, verified under the shortest cap asked for (`SolverConfig.lm.verify_iterations`). Every conflict then gets 40 global verification starts from each of three seed streams and its
grasp turns (`gtsam_fnlp.solver.verification_starts`), and LM runs from each start under every cap asked for.
A start that solves the conflict refutes it. Reports per cap the starts that solve their conflict, the conflicts
refuted, and the mean iterations of the starts that fail (the cost a cap saves). The stall rule of the solver
stops most runs before any cap.

    python bench/studies/bench_restart_length.py --caps 30 60 100 --n 8 --seed 9600000 [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from gtsam_fnlp import FactoredNLP, find_conflicts
from gtsam_fnlp.errors import UnsettledConflictError
from gtsam_fnlp.solver import solve_component, verification_starts
from manip_factors.builder import SOLVER, build_nlp
from manip_factors.generate import random_problem

SETTINGS = ("train", "blocks", "robots", "actions")
SEEDS = (0, 777, 778)  # seed streams of the verification starts
STARTS = 40  # global starts per stream


def conflicts(settings: list[str], n: int, seed: int, cap: int) -> list[tuple[str, int, list[int], FactoredNLP]]:
    """(setting, plan seed, conflict, the plan's NLP) for each plan of seed..seed+n-1 that LM calls infeasible and gnn
    answers, its verification starts under `cap` iterations."""
    found = []
    for setting in settings:
        for i in range(n):
            scene, actions = random_problem(setting, seed + i)
            nlp = build_nlp(scene, actions, SOLVER.replace(lm={"verify_iterations": cap}))
            if nlp.solve().feasible:
                continue
            try:
                result = find_conflicts(nlp, method="gnn", max_conflicts=1)
            except UnsettledConflictError:
                continue
            if len(result):
                found.append((setting, seed + i, sorted(result[0].variables), nlp))
                print(f"[{setting} {i + 1}/{n}] conflict of {len(result[0].variables)} variables", file=sys.stderr)
    return found


def runs(nlp: FactoredNLP, keys: list[int], caps: list[int]) -> dict[int, list[tuple[bool, int]]]:
    """Per cap, (solved, iterations) of every verification start of the conflict: the same starts under each cap."""
    out: dict[int, list[tuple[bool, int]]] = {cap: [] for cap in caps}
    for stream in SEEDS:
        config = nlp.config.replace(seed=stream, verify={"restarts": STARTS, "restarts_large": STARTS})
        for start in verification_starts(nlp, keys, config):
            for cap in caps:
                result = solve_component(nlp, keys, config, runs=[start], start_cap=cap)
                out[cap].append((result.feasible, result.iterations))
    return out


def run(settings: list[str], n: int, seed: int, caps: list[int]) -> dict[str, Any]:
    found = conflicts(settings, n, seed, min(caps))
    outcomes = [runs(nlp, keys, caps) for _, _, keys, nlp in found]
    summary: dict[str, Any] = {}
    for cap in caps:
        per_conflict = [o[cap] for o in outcomes]
        hits = [[it for ok, it in runs_ if ok] for runs_ in per_conflict]
        failed = [it for runs_ in per_conflict for ok, it in runs_ if not ok]
        summary[str(cap)] = {
            "conflicts": len(found),
            "refuted": sum(bool(h) for h in hits),
            "solving_starts": sum(len(h) for h in hits),
            "failing_starts": len(failed),
            "mean_failed_iterations": sum(failed) / max(len(failed), 1),
        }
        print(f"cap {cap}: {summary[str(cap)]}", file=sys.stderr)
    return {
        "settings": settings,
        "n": n,
        "seed": seed,
        "caps": caps,
        "summary": summary,
        "conflicts": [{"setting": s, "seed": p, "conflict": k} for s, p, k, _ in found],
    }


def report(out: dict[str, Any]) -> str:
    lines = [
        "| cap | conflicts | refuted | starts that solve | mean iterations of a failing start |",
        "|---|---|---|---|---|",
    ]
    for cap, s in out["summary"].items():
        lines.append(
            f"| {cap} | {s['conflicts']} | {s['refuted']} | {s['solving_starts']} | {s['mean_failed_iterations']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS))
    ap.add_argument("--n", type=int, default=8, help="plans per setting (those LM solves are skipped)")
    ap.add_argument("--seed", type=int, default=9600000, help="plan i uses seed + i")
    ap.add_argument("--caps", nargs="+", type=int, default=[30, 60, 100], help="restart iteration caps to compare")
    ap.add_argument("--json", metavar="PATH", help="also write the summary and the conflicts to PATH")
    args = ap.parse_args()
    out = run(args.settings, args.n, args.seed, args.caps)
    print(report(out))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
