"""`fnlp slam`: wrong loop closures of a pose graph, as minimal conflicts. JSON on stdout, logs on stderr."""

from __future__ import annotations

import argparse
import json
import sys

from slam_demo.io import DATASETS


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the `slam` subcommand on an argparse subparsers object."""
    p = subparsers.add_parser("slam", help="find inconsistent loop closures of a pose graph as minimal conflicts")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--g2o", metavar="FILE", help="a g2o / TORO pose-graph file")
    src.add_argument("--dataset", metavar="NAME", help=f"a gtsam dataset ({', '.join(DATASETS)})")
    p.add_argument("--outliers", type=int, default=0, metavar="K", help="plant K wrong loop closures first")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the planted outliers")
    p.add_argument("--mode", choices=("random", "local"), default="random", help="where outliers go (Vertigo)")
    p.add_argument("--group-size", type=int, default=1, help="consecutive, mutually consistent outliers per group")
    p.add_argument("--confidence", type=float, default=0.99, metavar="C", help="chi-square confidence")
    p.add_argument("--rrd", metavar="PATH", help="write a Rerun recording")
    p.add_argument("--png", metavar="PATH", help="write a PNG plot")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=main)
    return p


def report(result: object) -> dict:
    """The JSON document of a `pipeline.Run`."""
    g, d = result.graph, result.detection  # type: ignore[attr-defined]
    out: dict = {
        "graph": g.name,
        "poses": len(g.keys),
        "loop_closures": len(g.loop_closures),
        "flagged_edges": [[g.edges[n].i, g.edges[n].j] for n in d.flagged],
        "conflicts": [_conflict(g, c) for c in d.conflicts],
        "solves": d.solves,
        "seconds": d.seconds,
        "consistent_after": d.consistent_after,
        "noise_scale": g.meta.get("noise_scale"),
    }
    scores = result.scores()  # type: ignore[attr-defined]
    if scores is not None:
        out["precision"], out["recall"] = scores
    return out


def _conflict(graph: object, conflict: object) -> dict:
    """One conflict: its pose keys, its factors (edge indices of the pose graph, the prior as
    len(edges); the closure links of `slam_demo.nlp` are left out) and its loop closures as pairs."""
    edges = graph.edges  # type: ignore[attr-defined]
    poses = set(graph.keys)  # type: ignore[attr-defined]
    factors = sorted(i for i in conflict.constraints if i <= len(edges))  # type: ignore[attr-defined]
    return {
        "keys": sorted(k for k in conflict.variables if k in poses),  # type: ignore[attr-defined]
        "factors": factors,
        "loop_closures": [[edges[i].i, edges[i].j] for i in factors if i < len(edges) and edges[i].kind == "loop_closure"],
    }


def main(args: argparse.Namespace) -> int:
    """Run the detection described by `args`."""
    from gtsam_fnlp import FnlpError
    from slam_demo.pipeline import run

    try:
        result = run(args.g2o or args.dataset, args.outliers, args.seed, args.confidence,
                     mode=args.mode, group_size=args.group_size)
    except FnlpError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    doc = report(result)
    print(f"{doc['graph']}: {len(doc['flagged_edges'])} loop closures flagged, {doc['solves']} solves, "
          f"{doc['seconds']:.2f} s", file=sys.stderr)
    if args.rrd or args.png:
        from slam_demo import viz

        if args.rrd:
            viz.save_rrd(result, args.rrd)
        if args.png:
            viz.save_png(result, args.png)
    if args.json:
        print(json.dumps(doc))
    return 0


def _standalone(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fnlp")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(_standalone())
