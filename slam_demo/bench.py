"""Side-by-side benchmark: our conflict-based detection against GNC-TLS on gtsam's pose graphs.

    python -m slam_demo.bench [--out DIR] [--quick] [--graphs NAME ...]

For each graph and outlier rate (share of its loop closures, random Vertigo outliers, seed
0), both methods see the same planted, noise-calibrated graph. Prints a table and saves
`slam_bench.json` and `slam_bench.png` in DIR. GNC runs under a time limit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from slam_demo.detect import detect
from slam_demo.gnc import gnc_detect
from slam_demo.outliers import precision_recall
from slam_demo.pipeline import prepare

# graph -> outlier rates. w10000 and sphere2500 are capped to the rates that fit a run here.
PLAN: dict[str, tuple[float, ...]] = {
    "w100.graph": (0.01, 0.05, 0.10, 0.20),
    "sphere2500.txt": (0.01, 0.05),
    "w10000.graph": (0.01,),
}
QUICK: dict[str, tuple[float, ...]] = {"w100.graph": (0.05, 0.20)}


def bench_one(name: str, rate: float, confidence: float, gnc_limit: float, seed: int = 0) -> dict:
    """Both methods on `name` with `rate` of its loop closures planted wrong."""
    from slam_demo.io import load

    k = max(1, round(rate * len(load(name).loop_closures)))
    start = time.perf_counter()
    graph, planted = prepare(name, k, seed)
    prepared = time.perf_counter() - start  # planting and noise calibration: shared input, timed for neither
    ours = detect(graph, confidence)
    p, r = precision_recall(ours.flagged, planted or ())
    gnc = gnc_detect(graph, confidence, time_limit=gnc_limit)
    gp, gr = precision_recall(gnc.flagged, planted or ()) if gnc.finished else (None, None)
    return {
        "graph": name, "rate": rate, "outliers": k, "ours": {"precision": p, "recall": r, "seconds": ours.seconds,
        "solves": ours.solves, "conflicts": len(ours.conflicts), "consistent_after": ours.consistent_after},
        "gnc": {"precision": gp, "recall": gr, "seconds": gnc.seconds, "finished": gnc.finished},
        "noise_scale": graph.meta.get("noise_scale"), "prepare_seconds": prepared, "seed": seed,
    }


def _fmt(x: float | None) -> str:
    return "  -  " if x is None else f"{x:5.2f}"


def table(rows: list[dict]) -> str:
    """The rows as a fixed-width text table."""
    head = f"{'graph':<15}{'rate':>5}{'K':>6} | {'P':>5} {'R':>5} {'sec':>7} {'solves':>7} | {'P':>5} {'R':>5} {'sec':>7}"
    lines = [f"{'':<26} | {'ours (conflicts + hitting set)':^27} | {'GNC-TLS':^19}", head, "-" * len(head)]
    for r in rows:
        o, g = r["ours"], r["gnc"]
        gsec = f"{g['seconds']:7.2f}" + ("" if g["finished"] else "+")
        lines.append(f"{r['graph']:<15}{r['rate']:>5.2f}{r['outliers']:>6} | {_fmt(o['precision'])} {_fmt(o['recall'])} "
                     f"{o['seconds']:7.2f} {o['solves']:7d} | {_fmt(g['precision'])} {_fmt(g['recall'])} {gsec}")
    lines.append("'+': GNC stopped at its time limit (no result)")
    return "\n".join(lines)


def plot(rows: list[dict], path: str) -> None:
    """Recall and seconds against outlier rate, ours vs GNC, one colour per graph."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name in dict.fromkeys(r["graph"] for r in rows):
        rs = [r for r in rows if r["graph"] == name]
        x = [r["rate"] * 100 for r in rs]
        line = axes[0].plot(x, [r["ours"]["recall"] for r in rs], "o-", label=f"ours {name}")[0]
        axes[0].plot(x, [r["gnc"]["recall"] if r["gnc"]["finished"] else float("nan") for r in rs], "x--",
                     color=line.get_color(), label=f"GNC {name}")
        axes[1].plot(x, [r["ours"]["seconds"] for r in rs], "o-", color=line.get_color())
        axes[1].plot(x, [r["gnc"]["seconds"] for r in rs], "x--", color=line.get_color())
    axes[0].set(xlabel="outliers (% of loop closures)", ylabel="recall", ylim=(0, 1.05))
    axes[1].set(xlabel="outliers (% of loop closures)", ylabel="seconds", yscale="log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/slam_bench", help="directory for slam_bench.json / .png")
    parser.add_argument("--quick", action="store_true", help="w100 only, two rates")
    parser.add_argument("--confidence", type=float, default=0.99)
    parser.add_argument("--graphs", nargs="+", choices=sorted(PLAN), help="only these graphs (default: all)")
    parser.add_argument("--gnc-limit", type=float, default=120.0, help="seconds GNC may run per graph")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    plan = QUICK if args.quick else {g: r for g, r in PLAN.items() if not args.graphs or g in args.graphs}
    for name, rates in plan.items():
        for rate in rates:
            rows.append(bench_one(name, rate, args.confidence, args.gnc_limit))
            print(f"done {name} {rate:.2f}", file=sys.stderr)
    text = table(rows)
    print(text)
    with open(os.path.join(args.out, "slam_bench.json"), "w") as f:
        json.dump({"confidence": args.confidence, "gnc_limit": args.gnc_limit, "rows": rows}, f, indent=1)
    plot(rows, os.path.join(args.out, "slam_bench.png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
