"""Where each extraction method's seconds go, by phase of the search, on the infeasible NLPs of a dataset.

Every solve of the oracle is timed and put under the phase that asked for it: the final conflict's `verify`
restarts, `confirm`, `solve_from` (a refuted conflict's retry), Alg. 1's `narrowed` search, the reducer
(`deletion_filter`, `quickxplain`), a `full check` (a strict solve inside `reduce_confirmed`), Alg. 1's
candidate `screen`, and the Oracle's `label` solve; each split by answer (F feasible, I infeasible). This is
how Table III's gap to the Oracle was read (docs/results.md, Table III). Each NLP runs every method
in turn, in one process, as `fnlp bench` does.

    python bench/studies/bench_phases.py --data DATA_DIR/actions_test [--methods gnn,oracle] [--limit N]
        [--model M] [--rows FILE] [--json]
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from gnn.bench import METHODS, checked_methods, method_call
from gnn.dataset import load_dataset
from gnn.method import prepare_model
from gnn.presets import is_gnn
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.io import rebuild_record
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.registry import default_oracle, find_conflicts, split_methods

# (function on the call stack, the end of its file's name, phase), first match wins: a verification inside a
# reduction is a verification. The solves of Alg. 1's smaller_tries fall under the narrowing and the reducer.
PHASES = (
    ("verify", "oracle.py", "verify"),
    ("solve_from", "oracle.py", "solve_from"),
    ("confirm", "oracle.py", "confirm"),
    ("narrowed", "guided.py", "narrowed"),
    ("deletion_filter", "deletion.py", "deletion_filter"),
    ("quickxplain", "quickxplain.py", "quickxplain"),
    ("search", "expert.py", "expert"),
    ("reduce_confirmed", "confirmed.py", "full check"),
    ("guided_conflicts", "guided.py", "screen"),
    ("labelled_conflict", "guided.py", "label"),
)
STACK_DEPTH = 16


def phase_of_caller() -> str:
    """The phase of the solve being made: the first of PHASES among the calling functions' names."""
    calls = []
    frame = sys._getframe(2)
    for _ in range(STACK_DEPTH):
        if frame is None:
            break
        calls.append((frame.f_code.co_name, frame.f_code.co_filename))
        frame = frame.f_back
    return next(
        (
            phase
            for function, file, phase in PHASES
            if any(name == function and path.endswith(file) for name, path in calls)
        ),
        "other",
    )


@contextmanager
def timed_solves(log: list[tuple[str, bool, float, int]]) -> Iterator[None]:
    """Within the block, every oracle solve appends (phase, feasible, seconds, solves) to `log`."""
    run, solve_if_feasible = FeasibilityOracle._run, FeasibilityOracle._solve_if_feasible

    def timing(solve: Callable[..., Any], feasible_of: Callable[[Any], bool]) -> Callable[..., Any]:
        def timed(self: FeasibilityOracle, component: frozenset[int], runs: Any, **options: Any) -> Any:
            phase, before, start = phase_of_caller(), self.solves, time.perf_counter()
            result = solve(self, component, runs, **options)
            log.append((phase, feasible_of(result), time.perf_counter() - start, self.solves - before))
            return result

        return timed

    FeasibilityOracle._run = timing(run, bool)
    FeasibilityOracle._solve_if_feasible = timing(solve_if_feasible, lambda r: r is not None)
    try:
        yield
    finally:
        FeasibilityOracle._run, FeasibilityOracle._solve_if_feasible = run, solve_if_feasible


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="a dataset folder (fnlp generate)")
    ap.add_argument(
        "--methods",
        default="gnn,oracle",
        help=f"comma-separated, of: {', '.join(METHODS)}, or a GNN method with options (gnn[narrow=false])",
    )
    ap.add_argument("--model", default=None, help="GNN checkpoint (default: the shipped one)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N infeasible NLPs (0: all)")
    ap.add_argument("--rows", default=None, help="also write each NLP's phases per method, as JSON")
    ap.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    args = ap.parse_args()
    methods = split_methods(args.methods)
    try:
        names = checked_methods(methods)
    except FnlpError as err:
        ap.error(str(err))
    records = [r for r in load_dataset(args.data) if r.conflicts]
    records = records[: args.limit] if args.limit else records
    if not records:
        ap.error(f"{args.data} holds no infeasible NLP")
    model = None
    if any(is_gnn(name) for name in names.values()):
        model, _ = prepare_model(args.model, rebuild_record(records[0]))
    totals: dict[str, dict[str, list[float]]] = {m: collections.defaultdict(lambda: [0, 0.0]) for m in methods}
    rows = []
    log: list[tuple[str, bool, float, int]] = []
    with timed_solves(log):
        for i, rec in enumerate(records):
            nlp = rebuild_record(rec)
            row: dict[str, Any] = {"seed": rec.meta.get("seed"), "variables": len(nlp), "label": len(rec.conflicts[0])}
            for label in methods:
                method, options = method_call(label, rec, nlp, model)
                log.clear()
                oracle = default_oracle(nlp)
                start = time.perf_counter()
                found = find_conflicts(nlp, method=method, oracle=oracle, **options)
                seconds = time.perf_counter() - start
                phases: dict[str, list[float]] = collections.defaultdict(lambda: [0, 0.0])
                for phase, feasible, dt, solves in log:
                    key = f"{phase}:{'F' if feasible else 'I'}"
                    for acc in (phases[key], totals[label][key]):
                        acc[0] += solves
                        acc[1] += dt
                totals[label]["TOTAL"][0] += oracle.solves
                totals[label]["TOTAL"][1] += seconds
                size = len(found[0].variables) if len(found) else 0
                row[label] = {"seconds": seconds, "solves": oracle.solves, "conflict": size, "phases": dict(phases)}
            rows.append(row)
            print(
                f"[{i + 1}/{len(records)}] seed {row['seed']}: "
                + ", ".join(
                    f"{m} {row[m]['conflict']} vars {row[m]['solves']} solves {row[m]['seconds']:.2f} s"
                    for m in methods
                ),
                file=sys.stderr,
                flush=True,
            )
    summary = {
        m: {k: {"solves": int(v[0]), "seconds": round(v[1], 3)} for k, v in sorted(t.items())}
        for m, t in totals.items()
    }
    if args.rows:
        with open(args.rows, "w") as f:
            json.dump(rows, f, indent=1)
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        print()
        return
    for m, phases in summary.items():
        print(f"{m}: {phases['TOTAL']['solves']} solves, {phases['TOTAL']['seconds']:.1f} s")
        for k, v in phases.items():
            if k != "TOTAL":
                print(f"  {k:20s} {v['solves']:6d} solves {v['seconds']:8.2f} s")


if __name__ == "__main__":
    main()
