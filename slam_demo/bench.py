"""Side-by-side benchmark: our conflict-based detection against GNC-TLS on gtsam's pose graphs.

    python -m slam_demo.bench [--graphs NAME ...] [--rates R ...] [--modes MODE ...] [--seeds N]
                              [--gnc-limit S] [--out DIR] [--quick]

Runs every graph × outlier rate (share of its loop closures) × outlier mode × seed. Both
methods see the same planted, noise-calibrated graph: "random" plants Vertigo's random wrong
closures, "local" ones between poses at most 20 apart, "grouped" random groups of
`--group-size` consecutive closures sharing one measurement (mutually consistent). GNC is
gtsam's GncLMOptimizer with the TLS loss, odometry and the prior as known inliers, in a child
process stopped at `--gnc-limit` seconds (a run stopped there has no result). Prints a table
of the means over seeds and writes, in DIR, `slam_bench.json` (every run, rewritten after
each one, and the means) and `slam_bench.png` (precision and recall against rate; seconds
against graph size: the scaling plot).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from slam_demo.detect import detect
from slam_demo.gnc import gnc_detect
from slam_demo.io import load
from slam_demo.outliers import precision_recall
from slam_demo.pipeline import prepare

GRAPHS = ("w100.graph", "sphere2500.txt", "w10000.graph")
RATES = (0.01, 0.05, 0.10, 0.20)
MODES = ("random", "grouped")
MODE_CHOICES = ("random", "local", "grouped")
QUICK = {
    "graphs": ("w100.graph",),
    "rates": (0.05, 0.20),
    "modes": ("random", "grouped"),
    "seeds": 1,
    "gnc_limit": 30.0,
}


@dataclass(frozen=True)
class Case:
    """One benchmark run: a graph, a share of its loop closures planted wrong, how they are planted, a seed."""

    graph: str
    rate: float
    mode: str
    seed: int
    group_size: int = 5
    per_axis: bool | None = None  # the noise calibrated per whitened axis too (`slam_demo.axes`; None: where it can)

    def inject(self) -> dict:
        """`prepare`'s outlier arguments for this case's mode."""
        if self.mode == "grouped":
            return {"mode": "random", "group_size": self.group_size}
        return {"mode": self.mode}


def cases(
    graphs: Iterable[str],
    rates: Iterable[float],
    modes: Iterable[str],
    seeds: int,
    group_size: int = 5,
    per_axis: bool | None = None,
) -> list[Case]:
    """The plan: graphs × rates × modes × seeds 0..seeds-1, small graphs first."""
    return [Case(g, r, m, s, group_size, per_axis) for g in graphs for r in rates for m in modes for s in range(seeds)]


def bench_one(case: Case, confidence: float, gnc_limit: float | None) -> dict:
    """Both methods on one case; GNC is skipped when `gnc_limit` is None."""
    base = load(case.graph)
    k = max(1, round(case.rate * len(base.loop_closures)))
    start = time.perf_counter()
    graph, planted = prepare(case.graph, k, case.seed, per_axis=case.per_axis, **case.inject())
    prepared = time.perf_counter() - start  # planting and noise calibration: shared input, timed for neither
    ours = detect(graph, confidence)
    p, r = precision_recall(ours.flagged, planted or ())
    row = {
        "graph": case.graph,
        "poses": len(base.keys),
        "closures": len(base.loop_closures),
        "rate": case.rate,
        "mode": case.mode,
        "group_size": case.group_size if case.mode == "grouped" else 1,
        "seed": case.seed,
        "outliers": k,
        "noise_scale": graph.meta.get("noise_scale"),
        "prepare_seconds": prepared,
        "ours": {
            "precision": p,
            "recall": r,
            "seconds": ours.seconds,
            "solves": ours.solves,
            "flagged": len(ours.flagged),
            "conflicts": len(ours.conflicts),
            "consistent_after": ours.consistent_after,
            "untested": len(ours.untested),
        },
        "gnc": None,
    }
    if gnc_limit is not None:
        gnc = gnc_detect(graph, confidence, time_limit=gnc_limit)
        gp, gr = precision_recall(gnc.flagged, planted or ()) if gnc.finished else (None, None)
        row["gnc"] = {"precision": gp, "recall": gr, "seconds": gnc.seconds, "finished": gnc.finished}
    return row


def _mean(values: Sequence[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return statistics.fmean(known) if known else None


def summarise(rows: list[dict]) -> list[dict]:
    """Means over seeds per (graph, rate, mode); GNC's only over the runs it finished."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["graph"], r["rate"], r["mode"]), []).append(r)
    out = []
    for (graph, rate, mode), rs in groups.items():
        gnc = [r["gnc"] for r in rs if r["gnc"] is not None]
        finished = [g for g in gnc if g["finished"]]
        out.append(
            {
                "graph": graph,
                "poses": rs[0]["poses"],
                "closures": rs[0]["closures"],
                "rate": rate,
                "mode": mode,
                "seeds": len(rs),
                "outliers": rs[0]["outliers"],
                "ours": {
                    key: _mean([r["ours"][key] for r in rs]) for key in ("precision", "recall", "seconds", "solves")
                }
                | {"consistent_after": sum(r["ours"]["consistent_after"] for r in rs)},
                "gnc": None
                if not gnc
                else {
                    "precision": _mean([g["precision"] for g in finished]),
                    "recall": _mean([g["recall"] for g in finished]),
                    "seconds": _mean([g["seconds"] for g in gnc]),
                    "finished": len(finished),
                    "runs": len(gnc),
                },
            }
        )
    return out


def _fmt(x: float | None) -> str:
    return "  -  " if x is None else f"{x:5.2f}"


def table(summary: list[dict]) -> str:
    """The means as a fixed-width text table."""
    head = (
        f"{'graph':<15}{'mode':>8}{'rate':>5}{'K':>6}{'n':>3} | {'P':>5} {'R':>5} {'sec':>7} {'solves':>7} "
        f"| {'P':>5} {'R':>5} {'sec':>7}"
    )
    lines = [f"{'':<37} | {'ours (conflicts + hitting set)':^27} | {'GNC-TLS':^19}", head, "-" * len(head)]
    for r in summary:
        o, g = r["ours"], r["gnc"]
        if g is None:
            gnc = f"{'not run':>19}"
        else:
            mark = (
                "" if g["finished"] == g["runs"] else ("+" if not g["finished"] else f"({g['finished']}/{g['runs']})")
            )
            gnc = f"{_fmt(g['precision'])} {_fmt(g['recall'])} {g['seconds']:7.2f}{mark}"
        lines.append(
            f"{r['graph']:<15}{r['mode']:>8}{r['rate']:>5.2f}{r['outliers']:>6}{r['seeds']:>3} | "
            f"{_fmt(o['precision'])} {_fmt(o['recall'])} {o['seconds']:7.2f} {o['solves']:7.0f} | {gnc}"
        )
    lines.append(
        "means over n seeds; '+': GNC stopped at its time limit in every run (no result), "
        "(f/n): it finished f of n runs, P and R over those"
    )
    return "\n".join(lines)


def plot(summary: list[dict], path: str) -> None:
    """Precision/recall against outlier rate, and seconds against graph size (the scaling plot), ours vs GNC."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    colours: dict[str, str] = {}
    for name, mode in dict.fromkeys((r["graph"], r["mode"]) for r in summary):
        rs = sorted((r for r in summary if r["graph"] == name and r["mode"] == mode), key=lambda r: r["rate"])
        x = [100 * r["rate"] for r in rs]
        style = "-" if mode == "random" else ":"
        line = axes[0].plot(
            x, [r["ours"]["precision"] for r in rs], "o" + style, label=f"{name} {mode}", color=colours.get(name)
        )[0]
        colours[name] = line.get_color()
        axes[1].plot(x, [r["ours"]["recall"] for r in rs], "o" + style, color=colours[name])
        gnc = [r["gnc"] for r in rs]
        if any(g and g["finished"] for g in gnc):
            axes[0].plot(
                x, [g["precision"] if g and g["finished"] else float("nan") for g in gnc], "x--", color=colours[name]
            )
            axes[1].plot(
                x, [g["recall"] if g and g["finished"] else float("nan") for g in gnc], "x--", color=colours[name]
            )
    for rate, mode in dict.fromkeys((r["rate"], r["mode"]) for r in summary):
        rs = sorted((r for r in summary if r["rate"] == rate and r["mode"] == mode), key=lambda r: r["closures"])
        x = [r["closures"] for r in rs]
        style = "-" if mode == "random" else ":"
        line = axes[2].plot(x, [r["ours"]["seconds"] for r in rs], "o" + style, label=f"ours {mode} {100 * rate:g} %")[
            0
        ]
        done = [(xi, r["gnc"]) for xi, r in zip(x, rs) if r["gnc"]]
        if done:
            axes[2].plot(
                [xi for xi, _ in done],
                [g["seconds"] for _, g in done],
                "x--",
                color=line.get_color(),
                label=f"GNC {mode} {100 * rate:g} %",
            )
            stopped = [(xi, g["seconds"]) for xi, g in done if not g["finished"]]
            if stopped:
                axes[2].plot(*zip(*stopped), "^", color=line.get_color(), markersize=9)
    axes[0].set(xlabel="outliers (% of loop closures)", ylabel="precision", ylim=(0, 1.05), title="o ours, x GNC")
    axes[1].set(xlabel="outliers (% of loop closures)", ylabel="recall", ylim=(0, 1.05))
    axes[2].set(
        xlabel="loop closures in the graph",
        ylabel="seconds",
        xscale="log",
        yscale="log",
        title="scaling (^: GNC stopped at its limit)",
    )
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m slam_demo.bench",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--graphs", nargs="+", default=list(GRAPHS), metavar="NAME", help="gtsam datasets or pose-graph files"
    )
    parser.add_argument(
        "--rates",
        nargs="+",
        type=float,
        default=list(RATES),
        metavar="R",
        help="outliers as shares of each graph's loop closures",
    )
    parser.add_argument(
        "--modes", nargs="+", choices=MODE_CHOICES, default=list(MODES), help="how outliers are planted"
    )
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 per graph, rate and mode")
    parser.add_argument("--group-size", type=int, default=5, help="wrong closures per group in mode 'grouped'")
    parser.add_argument("--gnc-limit", type=float, default=120.0, help="seconds GNC may run per case")
    parser.add_argument("--no-gnc", action="store_true", help="run ours only")
    axes = parser.add_mutually_exclusive_group()
    axes.add_argument(
        "--per-axis",
        dest="per_axis",
        action="store_const",
        const=True,
        help="calibrate each whitened axis's noise too, on every graph (default: where the graph has the redundancy)",
    )
    axes.add_argument(
        "--one-scale", dest="per_axis", action="store_const", const=False, help="one noise scale for every axis"
    )
    parser.add_argument("--confidence", type=float, default=0.99, help="chi-square confidence of both methods")
    parser.add_argument("--out", default="out/slam_bench", help="directory for slam_bench.json and slam_bench.png")
    parser.add_argument(
        "--quick", action="store_true", help="w100 only, rates 0.05 and 0.2, random and grouped, 1 seed, GNC limit 30 s"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.quick:
        for key, value in QUICK.items():
            setattr(args, key, value)
    os.makedirs(args.out, exist_ok=True)
    gnc_limit = None if args.no_gnc else args.gnc_limit
    plan = cases(args.graphs, args.rates, args.modes, args.seeds, args.group_size, args.per_axis)
    rows: list[dict] = []
    path = os.path.join(args.out, "slam_bench.json")
    for n, case in enumerate(plan, 1):
        rows.append(bench_one(case, args.confidence, gnc_limit))
        o = rows[-1]["ours"]
        print(
            f"[{n}/{len(plan)}] {case.graph} {case.mode} {case.rate:.2f} seed {case.seed}: "
            f"P {o['precision']:.3f} R {o['recall']:.3f} {o['seconds']:.1f} s",
            file=sys.stderr,
            flush=True,
        )
        _write(path, args, rows)
    summary = _write(path, args, rows)
    print(table(summary))
    plot(summary, os.path.join(args.out, "slam_bench.png"))
    return 0


def _write(path: str, args: argparse.Namespace, rows: list[dict]) -> list[dict]:
    """Write every run so far and their means to `path`; return the means."""
    summary = summarise(rows)
    keys = ("graphs", "rates", "modes", "seeds", "group_size", "confidence", "per_axis")
    settings = {k: getattr(args, k) for k in keys}
    with open(path, "w", encoding="utf-8") as f:
        json.dump(
            {
                "settings": settings,
                "gnc_limit": None if args.no_gnc else args.gnc_limit,
                "command": "python -m slam_demo.bench " + " ".join(sys.argv[1:]),
                "summary": summary,
                "rows": rows,
            },
            f,
            indent=1,
        )
    return summary


if __name__ == "__main__":
    raise SystemExit(main())
