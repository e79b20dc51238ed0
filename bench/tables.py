"""Tables I-III as markdown, next to the paper's, from the JSON that `fnlp evaluate` and `fnlp bench` wrote.

    python bench/tables.py OUT            # reads eval_{set}.json, evalmc_{set}.json and bench_{set}.json there

`evalmc_{set}.json` is Tables I-II on the held-out sets labelled with up to ten conflicts per plan
(`{set}_test_mc10`, the paper's labels: a variable is infeasible when it lies in any minimal conflict).

Nothing here computes a result: it only lays out what the commands in
`bench/reproduce_tables.sh` measured, beside the numbers printed in the paper.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

SETS = ("train", "blocks", "robots", "actions")
TITLES = {"train": "Train", "blocks": "+Blocks", "robots": "+Robots", "actions": "+Actions"}
ARCHS = ("gnn", "mlp", "mlp_seq")

# The paper's Tables I-III (Ortiz-Haro et al., ICRA 2023), for comparison only.
PAPER_TABLE1 = {
    "gnn": ((94.7, 95.4), (96.1, 95.2), (95.7, 95.3), (94.6, 94.1)),
    "mlp": ((93.0, 82.2), (93.4, 80.8), (93.0, 80.8), (91.0, 48.0)),
    "mlp_seq": ((83.5, 88.1), (82.3, 88.8), (82.1, 88.8), (74.0, 75.3)),
}
PAPER_TABLE2 = {
    "gnn": ((71.2, 54.1), (58.9, 33.3), (70.2, 55.3), (57.1, 41.9)),
    "mlp": ((58.5, 54.6), (34.5, 53.2), (55.2, 37.6), (22.1, 35.5)),
    "mlp_seq": ((65.7, 26.0), (28.6, 21.2), (61.3, 9.5), (36.3, 11.0)),
}
PAPER_TABLE3 = {
    "gnn-e": ((1.57, 2.25), (1.44, 2.09), (1.66, 2.14), (1.50, 2.19)),
    "gnn-g1": ((1, 1), (1, 1), (1, 1), (1, 1)),
    "oracle": ((0.83, 0.97), (0.62, 0.79), (0.83, 0.84), (0.71, 0.86)),
    "expert": ((3.66, 4.32), (3.13, 5.06), (4.33, 4.62), (3.33, 4.56)),
    "quickxplain": ((3.50, 64.1), (3.30, 163), (3.50, 66.5), (3.83, 128)),
}


def pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def num(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def load(folder: Path, stem: str) -> dict[str, dict[str, Any]]:
    """{set: document} for the sets whose `{stem}_{set}.json` exists."""
    return {s: json.loads(p.read_text()) for s in SETS if (p := folder / f"{stem}_{s}.json").exists()}


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def table1_2(evals: dict[str, dict[str, Any]]) -> str:
    sets = [s for s in SETS if s in evals]
    header = [""] + [TITLES[s] for s in sets]
    t1, t2, auc = [], [], []
    for arch in ARCHS:
        if not any(arch in evals[s] for s in sets):
            continue
        ours1, ours2, ours_auc = [arch], [arch], [arch]
        for s in sets:
            r = evals[s].get(arch)
            ours1.append("—" if r is None else f"({pct(r['acc_feasible'])}, {pct(r['acc_infeasible'])})")
            ours2.append("—" if r is None else f"({pct(r['found_ratio'])}, {pct(r['minimal_ratio'])})")
            best = None if r is None else r.get("best_threshold")  # an evaluation may lack it
            balanced = (
                ""
                if best is None
                else (f"; {pct(min(best['acc_feasible'], best['acc_infeasible']))} @ {best['delta']:.2f}")
            )
            ours_auc.append(("—" if r is None else pct(r.get("auc"))) + balanced)  # an evaluation may lack it
        t1 += [ours1, [f"paper {arch}"] + [str(PAPER_TABLE1[arch][SETS.index(s)]) for s in sets]]
        t2 += [ours2, [f"paper {arch}"] + [str(PAPER_TABLE2[arch][SETS.index(s)]) for s in sets]]
        auc.append(ours_auc)
    counts = ["records / conflicts"] + [
        f"{evals[s][next(iter(evals[s]))]['counts']['records']} / {evals[s][next(iter(evals[s]))]['counts']['conflicts']}"
        for s in sets
    ]
    return (
        "Table I — accuracy (feasible, infeasible variables), %\n\n"
        + table(header, t1 + [counts])
        + "\n\nTable II — (found / total, minimal / found), %\n\n"
        + table(header, t2)
        + "\n\nAUC of telling infeasible from feasible variables (threshold-free; not in the paper), %; then the best "
        + "min(acc) over δ @ that δ, chosen on the graded set (an upper bound for a calibrated δ = 0.5)\n\n"
        + table(header, auc)
    )


def speedup_rows(
    benches: dict[str, dict[str, Any]],
    sets: list[str],
    methods: list[str],
    cost: Callable[[dict[str, Any]], float],
    base: str = "quickxplain",
    slowdown: bool = False,
) -> list[list[str]]:
    """Per method, `base`'s `cost` over the method's on each set ("—" where either is missing or zero);
    with `slowdown`, the method's over `base`'s."""

    def cell(s: str, m: str) -> str:
        if m not in benches[s] or base not in benches[s] or not cost(benches[s][m]) or not cost(benches[s][base]):
            return "—"
        if slowdown:
            return f"{cost(benches[s][m]) / cost(benches[s][base]):.2f}"
        return f"{cost(benches[s][base]) / cost(benches[s][m]):.2f}x"

    return [[m] + [cell(s, m) for s in sets] for m in methods]


def per_solve_rows(benches: dict[str, dict[str, Any]], sets: list[str], methods: list[str]) -> list[list[str]]:
    """Per method, its seconds per solve over the Oracle's, beside the paper's (from its Table III pairs).

    A method's speed-up over another is its solve ratio times this cost ratio: where the paper's QuickXplain
    and ours solve about as many NLPs more than the Oracle, a gap in speed-up is a gap in what a solve costs.
    """

    def ours(s: str, m: str) -> str:
        r, o = benches[s].get(m), benches[s].get("oracle")
        if not r or not o or not r["solves"] or not o["solves"] or not o["seconds"]:
            return "—"
        return f"{(r['seconds'] / r['solves']) / (o['seconds'] / o['solves']):.2f}"

    def paper(s: str, m: str) -> str:
        (n, t), (n_o, t_o) = PAPER_TABLE3[m][SETS.index(s)], PAPER_TABLE3["oracle"][SETS.index(s)]
        return f"{(t / n) / (t_o / n_o):.2f}"

    rows = []
    for m in methods:
        rows.append([m] + [ours(s, m) for s in sets])
        if m in PAPER_TABLE3:
            rows.append([f"paper {m}"] + [paper(s, m) for s in sets])
    return rows


def table3(benches: dict[str, dict[str, Any]]) -> str:
    sets = [s for s in SETS if s in benches]
    header = [""] + [TITLES[s] for s in sets]
    seen = [m for s in sets for m in benches[s]]
    methods = [m for m in PAPER_TABLE3 if m in seen] + [m for m in dict.fromkeys(seen) if m not in PAPER_TABLE3]
    rows = []
    for m in methods:
        row = [m]
        for s in sets:
            r = benches[s].get(m)
            row.append("—" if r is None else f"({num(r['solves_rel'])}, {num(r['seconds_rel'])})")
        rows.append(row)
        if m in PAPER_TABLE3:  # methods of our own (gnn, gnn[calibrated=true]) have no paper row
            rows.append([f"paper {m}"] + [str(PAPER_TABLE3[m][SETS.index(s)]) for s in sets])
    speedups = speedup_rows(benches, sets, methods, lambda r: r["seconds"])
    absolute = ["gnn-g1 solves / s"] + [
        f"{benches[s]['gnn-g1']['solves']} / {benches[s]['gnn-g1']['seconds']:.1f}" if "gnn-g1" in benches[s] else "—"
        for s in sets
    ]
    out = (
        "Table III — (solves, seconds) relative to gnn-g1\n\n"
        + table(header, rows + [absolute])
        + "\n\nSpeed-up over QuickXplain (its seconds / the method's)\n\n"
        + table(header, speedups)
        + "\n\nSpeed-up over the Expert (issue #6's goal: >= 5x)\n\n"
        + table(header, speedup_rows(benches, sets, methods, lambda r: r["seconds"], base="expert"))
        + "\n\nSeconds over the Oracle's (issue #6's goal: <= 1.1)\n\n"
        + table(header, speedup_rows(benches, sets, methods, lambda r: r["seconds"], base="oracle", slowdown=True))
        + "\n\nSeconds per solve relative to the Oracle's (speed-up = solve ratio x this cost ratio)\n\n"
        + table(header, per_solve_rows(benches, sets, methods))
    )
    if all("verify_seconds" in benches[s][m] for s in sets for m in benches[s]):  # a bench may lack them
        search = speedup_rows(benches, sets, methods, lambda r: r["seconds"] - r["verify_seconds"])
        shares = ["verification, % of QuickXplain / gnn-g1 / Oracle seconds"] + [
            " / ".join(
                f"{100 * benches[s][m]['verify_seconds'] / benches[s][m]['seconds']:.0f}" if m in benches[s] else "—"
                for m in ("quickxplain", "gnn-g1", "oracle")
            )
            for s in sets
        ]
        out += (
            "\n\nSpeed-up over QuickXplain of the search alone (seconds less the final conflict's verification "
            "restarts, which every method pays once)\n\n" + table(header, search + [shares])
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    args = ap.parse_args()
    evals, benches = load(args.folder, "eval"), load(args.folder, "bench")
    every = load(args.folder, "evalmc")
    parts = []
    if evals:
        parts.append(table1_2(evals))
    if every:
        parts.append(
            "On the held-out sets labelled with every conflict (up to ten per plan, the paper's labels)\n\n"
            + table1_2(every)
        )
    if benches:
        parts.append(table3(benches))
    print("\n\n".join(parts) if parts else f"no eval_*.json or bench_*.json in {args.folder}")


if __name__ == "__main__":
    main()
