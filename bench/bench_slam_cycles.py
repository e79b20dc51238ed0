"""The SLAM detector with and without closed-form cycle passes, in one process, and the agreement that sets PASS_BELOW.

    python bench/bench_slam_cycles.py [--graphs NAME ...] [--rates R ...] [--seed S] [--json]
    python bench/bench_slam_cycles.py --agreement [--graphs NAME ...] [--rates R ...]

Timing: per graph and rate, `detect` runs twice on the same planted, calibrated graph, with every
cycle solved by LM and with `closed_form` (`slam_demo.cycles`), in alternating order; prints seconds,
solves, cycles passed in closed form, precision and recall, and whether both flag the same closures.

Agreement (`--agreement`): every cycle the detector tests (all solved by LM) also gets its first-order
χ² and a converged LM solve (tolerance 1e-10, from the oracle's solution); prints, per cut c, how many
cycles the closed form passes at χ²_lin ≤ c·threshold and how many of those the converged LM calls
inconsistent, and the converged LM's lowest score where χ²_lin ≥ c (why failures stay with LM).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from slam_demo.cycles import converged_chi2, loop_chi2
from slam_demo.detect import DetectorState, detect
from slam_demo.io import load
from slam_demo.outliers import precision_recall
from slam_demo.pipeline import prepare

CUTS = (0.5, 0.8, 1.0, 2.0, 4.0, 10.0)


def planted(graph: str, rate: float, seed: int):
    """The graph with `rate` of its loop closures planted wrong (random mode), calibrated, and the planted ones."""
    k = max(1, round(rate * len(load(graph).loop_closures)))
    return prepare(graph, k, seed)


def timing(graph: str, rate: float, seed: int) -> dict:
    """Both ways on one planted graph, in alternating order."""
    pose_graph, outliers = planted(graph, rate, seed)
    runs = {}
    for closed_form in (False, True) if seed % 2 == 0 else (True, False):
        d = detect(pose_graph, closed_form=closed_form)
        p, r = precision_recall(d.flagged, outliers or ())
        runs["closed_form" if closed_form else "solved"] = {
            "seconds": d.seconds,
            "solves": d.solves,
            "passed_closed_form": d.closed_form,
            "precision": p,
            "recall": r,
            "flagged": d.flagged,
        }
    same = runs["solved"]["flagged"] == runs["closed_form"]["flagged"]
    for run in runs.values():
        run["flagged"] = len(run["flagged"])
    speedup = runs["solved"]["seconds"] / runs["closed_form"]["seconds"]
    return {"graph": graph, "rate": rate, "seed": seed, **runs, "same_flagged": same, "speedup": speedup}


def agreement(graph: str, rate: float, seed: int) -> dict:
    """First-order χ² against a converged LM solve on every cycle the detector tests (see the docstring)."""
    pose_graph, _ = planted(graph, rate, seed)
    pairs: list[tuple[float, float]] = []

    def observe(state: DetectorState, n: int, path: list[int], variables: frozenset[int]) -> None:
        legs = state.legs(n, path)
        if legs is not None and state.known_conflict(variables) is None:
            factors = state.nlp.subgraph(state.nlp.induced_constraints(variables))
            start = state.nlp.solve(variables).values.extract(sorted(variables))
            pairs.append((loop_chi2(legs) / state.threshold, converged_chi2(factors, start) / state.threshold))

    detect(pose_graph, closed_form=False, observe=observe)
    linear, converged = np.array(pairs).T
    out: dict = {"graph": graph, "rate": rate, "seed": seed, "cycles": len(pairs), "cuts": []}
    for c in CUTS:
        passed = linear <= c
        above = linear >= c
        out["cuts"].append(
            {
                "cut": c,
                "passed": int(passed.sum()),
                "passed_but_inconsistent": int((passed & (converged > 1.0)).sum()),
                "lowest_converged_score_above": float(converged[above].min()) if above.any() else None,
            }
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--graphs", nargs="+", default=["w10000.graph"])
    ap.add_argument("--rates", nargs="+", type=float, default=[0.01])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--agreement", action="store_true", help="the closed form against converged LM, cycle by cycle")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for graph in args.graphs:
        for rate in args.rates:
            start = time.perf_counter()
            row = (agreement if args.agreement else timing)(graph, rate, args.seed)
            rows.append(row)
            if not args.json:
                print(_line(row), f"({time.perf_counter() - start:.0f} s)", flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))


def _line(row: dict) -> str:
    head = f"{row['graph']} {100 * row['rate']:g}% seed {row['seed']}:"
    if "cuts" in row:
        cuts = "; ".join(
            f"≤{c['cut']:g}: {c['passed']} passed, {c['passed_but_inconsistent']} inconsistent, "
            f"lowest LM ≥{c['cut']:g}: {_score(c['lowest_converged_score_above'])}"
            for c in row["cuts"]
        )
        return f"{head} {row['cycles']} cycles | {cuts}"
    s, c = row["solved"], row["closed_form"]
    return (
        f"{head} solved {s['seconds']:.1f} s, {s['solves']} solves, P {s['precision']:.3f} R {s['recall']:.3f} | "
        f"closed form {c['seconds']:.1f} s, {c['solves']} solves, {c['passed_closed_form']} passed, "
        f"P {c['precision']:.3f} R {c['recall']:.3f} | {row['speedup']:.2f}x, same flagged: {row['same_flagged']}"
    )


def _score(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


if __name__ == "__main__":
    main()
