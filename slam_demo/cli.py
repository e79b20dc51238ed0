"""`fnlp slam`: wrong loop closures of a pose graph, as minimal conflicts: on stdout the flagged closures and
the conflict of each (or, with --json, one JSON document); stages on stderr when it is a terminal."""

from __future__ import annotations

import argparse
from pathlib import Path

from gtsam_fnlp.cli import (
    ArgumentParser,
    dispatch,
    emit,
    log,
    non_negative_int,
    positive_int,
    probability,
    progress,
    script_command,
)
from slam_demo.io import DATASETS


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register the `slam` subcommand on an argparse subparsers object."""
    p = subparsers.add_parser("slam", help="find inconsistent loop closures of a pose graph as minimal conflicts")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--g2o", metavar="FILE", help="a g2o / TORO pose-graph file")
    src.add_argument("--dataset", metavar="NAME", help=f"a gtsam dataset ({', '.join(DATASETS)})")
    p.add_argument(
        "--outliers", type=non_negative_int, default=0, metavar="K", help="plant K wrong loop closures first"
    )
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="S", help="seed of the planted outliers")
    p.add_argument("--mode", choices=("random", "local"), default="random", help="where outliers go (Vertigo)")
    p.add_argument(
        "--group-size",
        type=positive_int,
        default=1,
        metavar="G",
        help="consecutive, mutually consistent outliers per group",
    )
    p.add_argument("--confidence", type=probability, default=0.99, metavar="C", help="chi-square confidence, in (0, 1)")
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
        "loop_closures": [
            [edges[i].i, edges[i].j] for i in factors if i < len(edges) and edges[i].kind == "loop_closure"
        ],
    }


def text(doc: dict) -> str:
    """`report`'s document for a reader: the counts, the flagged closures, and each conflict's closures and poses."""
    flagged = {tuple(e) for e in doc["flagged_edges"]}
    lines = [
        f"{doc['graph']}: {doc['poses']} poses, {doc['loop_closures']} loop closures, "
        f"{len(flagged)} flagged ({doc['solves']} solves, {doc['seconds']:.2f} s); "
        f"consistent without them: {'yes' if doc['consistent_after'] else 'no'}",
        "flagged loop closures (* below): " + (", ".join(f"{i}-{j}" for i, j in doc["flagged_edges"]) or "none"),
    ]
    for n, c in enumerate(doc["conflicts"], 1):
        closures = ", ".join(f"{i}-{j}" + ("*" if (i, j) in flagged else "") for i, j in c["loop_closures"])
        span = f"{len(c['keys'])} poses, {c['keys'][0]} to {c['keys'][-1]}" if c["keys"] else "no poses"
        lines.append(f"conflict {n} ({span}): loop closures {closures}")
    if "precision" in doc:
        lines.append(f"against the planted outliers: precision {doc['precision']:.2f}, recall {doc['recall']:.2f}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    """Run the detection described by `args`."""
    from slam_demo import viz
    from slam_demo.pipeline import run

    if args.rrd:  # what the pictures need, before the detection's seconds, not after them
        viz.require_recording("--rrd")
    if args.png:
        viz.require_plot("--png")
    for out in (args.rrd, args.png):
        if out:
            Path(out).parent.mkdir(parents=True, exist_ok=True)
    source = args.g2o or args.dataset
    planted = f", {args.outliers} planted outlier(s)" if args.outliers else ""
    progress(f"fnlp slam: {source}{planted}: detecting inconsistent loop closures ...")
    result = run(source, args.outliers, args.seed, args.confidence, mode=args.mode, group_size=args.group_size)
    doc = report(result)
    if args.rrd:
        viz.save_rrd(result, args.rrd)
    if args.png:
        viz.save_png(result, args.png)
    written = ([f"recording: {args.rrd}  (open with: {script_command('rerun')} {args.rrd})"] if args.rrd else []) + (
        [f"plot: {args.png}"] if args.png else []
    )
    if args.json:  # stdout is the document; the summary goes to stderr, the log
        log(text(doc).splitlines()[0])
    emit(args, doc, "\n".join([text(doc), *written]))
    return 0


def _standalone(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="fnlp")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return dispatch(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(_standalone())
