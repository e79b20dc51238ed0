"""Labelling cost of variants of the labeller against a baseline, on the same NLPs in one process.

A variant changes how `fnlp generate` labels: the Expert's order (the plan's restarts first, or
only when no prefix is infeasible) or the manipulation solver's settings (its stall rule, say).
Each NLP is labelled by every variant, in rotating order so drifts of this shared machine's
load fall on all alike. Reports seconds and solves per NLP (skipped NLPs cost their time, as in
`fnlp generate`), NLPs skipped, the speed-up over the first variant, and how many NLPs got the
same conflicts as under it. With --attack every variant's conflicts also face the independent
search of bench/bench_labels.py (local restarts included): a variant that labels faster but
proves fewer refutations makes more fake labels, and that count is the price of its speed.

    python bench/bench_label_speed.py [--variants default prefix_first] [--settings train blocks]
        [--n 8] [--seed 4000000] [--max-solves 100] [--attack] [--json]
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from manip_factors.builder import LABEL_SOLVER
from manip_factors.datagen import PAPER_SETTINGS, label_or_skip
from manip_factors.search import backtracking_search

# name -> (whole_first, changes of manip_factors.builder.LABEL_SOLVER by concern: `SolverConfig.replace`)
VARIANTS: dict[str, tuple[bool, dict[str, Any]]] = {
    "default": (True, {}),  # manip_factors.builder.LABEL_SOLVER as it is
    "prefix_first": (False, {}),
    "stall_10_0.1pct": (True, {"lm": {"stall_window": 10, "stall_decrease": 1e-3}}),  # the core's stall rule
    "stall_5_2pct": (True, {"lm": {"stall_window": 5, "stall_decrease": 0.02}}),
    "stall_3_2pct": (True, {"lm": {"stall_window": 3, "stall_decrease": 0.02}}),
    # "screened_1", "lm_adaptive" and "screened_only" are LABEL_SOLVER's own settings, the same as "default": named so
    # that a command can set each against its alternatives
    "screened_1": (True, {"policy": {"screened_attempts": 1}}),  # one reduction on provisional answers (LABEL_SOLVER's)
    "screened_2": (True, {"policy": {"screened_attempts": 2}}),  # two
    "screened_3": (True, {"policy": {"screened_attempts": 3}}),  # three (extraction's SOLVER)
    "restart_cap_20": (True, {"lm": {"restart_iterations": 20}}),  # restarts stop at 20 iterations, not 30
    # restarts as long as the first run: the stall rule stops them
    "restart_cap_100": (True, {"lm": {"restart_iterations": 100}}),
    # verification starts under a restart's cap, not 100
    "short_verification": (True, {"lm": {"verify_iterations": 30}}),
    # the whole-plan search returns to earlier keyframes
    "backtracking": (True, {"policy": {"search": backtracking_search}}),
    # one of each, not three and two
    "attempts_1_1": (True, {"policy": {"screened_attempts": 1, "strict_attempts": 1}}),
    # no whole-set retry from a refuted conflict's solution
    "no_retry": (True, {"policy": {"retry_from_refuted": False}}),
    # 12 verification restarts for large conflicts too, not 40
    "verify_12_all": (True, {"verify": {"restarts_large": 0}}),
    "lm_fixed": (True, {"lm": {"adaptive_lambda": False, "diagonal_damping": False}}),  # GTSAM's LM damping
    "lm_adaptive": (True, {"lm": {"adaptive_lambda": True, "diagonal_damping": False}}),  # Nielsen's lambda rule
    "lm_diagonal": (True, {"lm": {"adaptive_lambda": False, "diagonal_damping": True}}),  # Marquardt's diagonal damping
    "lm_adaptive_diagonal": (True, {"lm": {"adaptive_lambda": True, "diagonal_damping": True}}),  # both
    "screened_only": (True, {"policy": {"strict_attempts": 0}}),  # no reduction on full answers (SOLVER's)
    "strict_2": (True, {"policy": {"strict_attempts": 2}}),  # ... two (the core's)
    # a conflict's confirmation: its witness starts and 10 restarts, not 30
    "confirm_10": (True, {"verify": {"confirm_restarts": 10}}),
    "confirm_3": (True, {"verify": {"confirm_restarts": 3}}),  # ... and 3
    "no_search": (True, {"policy": {"search": None}}),  # no keyframe search before a plan is called unsettled
    # the keyframe search only before a plan is called unsettled: not at the first refutation, not in verification
    "search_unsettled_only": (True, {"policy": {"search_on_refutation": False}, "verify": {"search": None}}),
}


def _label(setting: str, seed: int, max_conflicts: int, variant: str, max_solves: int | None) -> tuple[Any, float, int]:
    """(the conflicts, or why the NLP was skipped), labelling seconds, solves; a skip costs its time, as in `fnlp generate`."""
    whole_first, overrides = VARIANTS[variant]
    record, skip = label_or_skip(
        setting,
        seed,
        max_conflicts,
        whole_first=whole_first,
        max_solves=max_solves,
        config=LABEL_SOLVER.replace(**overrides),
    )
    if record is None:
        return skip["error"], skip["seconds"], 0
    return record.conflicts, record.meta["seconds"], record.meta["solves"]


def _fake_count(setting: str, seed: int, conflicts: list[list[int]]) -> int:
    """How many of NLP `seed`'s labelled conflicts (variable indices, as a record's) the independent attack proves feasible."""
    from bench_labels import fake  # a sibling script: bench/ is on sys.path when this one runs

    from manip_factors.builder import build_nlp
    from manip_factors.generate import random_problem

    nlp = build_nlp(*random_problem(setting, seed))
    return sum(fake(nlp, frozenset(nlp.keys[i] for i in c), local=True) for c in conflicts)


def compare(
    setting: str,
    n: int,
    seed: int,
    max_conflicts: int,
    variants: list[str],
    max_solves: int | None = None,
    attack: bool = False,
) -> dict:
    """Every variant on NLPs seed..seed+n-1 of `setting`; the first is the baseline."""
    totals = {v: {"seconds": 0.0, "solves": 0, "skipped": 0, "same": 0, "conflicts": 0, "fake": 0} for v in variants}
    for i in range(n):
        order = variants[i % len(variants) :] + variants[: i % len(variants)]
        runs = {v: _label(setting, seed + i, max_conflicts, v, max_solves) for v in order}
        for v, (outcome, seconds, solves) in runs.items():
            totals[v]["seconds"] += seconds  # labelling only, as `fnlp generate` counts it
            totals[v]["solves"] += solves
            totals[v]["skipped"] += isinstance(outcome, str)
            totals[v]["same"] += outcome == runs[variants[0]][0]
            if not isinstance(outcome, str):
                totals[v]["conflicts"] += len(outcome)
                if attack and outcome:
                    totals[v]["fake"] += _fake_count(setting, seed + i, outcome)
    base = totals[variants[0]]["seconds"]
    return {
        "setting": setting,
        "n": n,
        "seed": seed,
        "max_conflicts": max_conflicts,
        "max_solves": max_solves,
        "variants": {
            v: {
                "s_per_nlp": t["seconds"] / n,
                "solves_per_nlp": t["solves"] / n,
                "skipped": t["skipped"],
                "same_as_baseline": t["same"],
                "speedup": base / t["seconds"],
                "conflicts": t["conflicts"],
                **({"fake": t["fake"]} if attack else {}),
            }
            for v, t in totals.items()
        },
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--variants",
        nargs="+",
        default=["default", "prefix_first"],
        choices=list(VARIANTS),
        help="the first is the baseline",
    )
    ap.add_argument("--settings", nargs="*", default=list(PAPER_SETTINGS))
    ap.add_argument("--n", type=int, default=8, help="NLPs per setting")
    ap.add_argument("--seed", type=int, default=4000000, help="NLP i uses seed + i")
    ap.add_argument("--max-conflicts", type=int, default=1)
    ap.add_argument("--max-solves", type=int, default=None, help="a labelling budget, as fnlp generate --max-solves")
    ap.add_argument(
        "--attack", action="store_true", help="count each variant's conflicts that bench_labels.py proves feasible"
    )
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = [
        compare(s, args.n, args.seed, args.max_conflicts, args.variants, args.max_solves, args.attack)
        for s in args.settings
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'setting':8} {'variant':16} {'s/NLP':>6} {'speed-up':>8} {'solves/NLP':>10} {'skipped':>7} same  fake")
    for r in rows:
        for v, m in r["variants"].items():
            fakes = f"{m['fake']}/{m['conflicts']}" if "fake" in m else "-"
            print(
                f"{r['setting']:8} {v:16} {m['s_per_nlp']:6.2f} {m['speedup']:7.2f}x {m['solves_per_nlp']:10.1f} "
                f"{m['skipped']:7d} {m['same_as_baseline']}/{r['n']}  {fakes}"
            )


if __name__ == "__main__":
    main()
