"""`fnlp`: the command line. Core subcommands live here; domains add theirs via entry points.

A package above the core adds a subcommand by declaring, in the entry-point group
``gtsam_fnlp.cli`` under the subcommand's name, a function ``add_parser(subparsers) -> None``
that registers an argparse subparser whose defaults carry ``func=callable(args) -> int``
(one function that adds several is listed under each name, and called once). Every subcommand that reports
results takes ``--json`` and then prints exactly one JSON document on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib.metadata import entry_points
from typing import Any

from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.extras import MissingExtraError, load_plugin

CLI_GROUP = "gtsam_fnlp.cli"


def emit(args: argparse.Namespace, document: dict[str, Any], text: str) -> None:
    """Print `document` as JSON when --json was given, else the human-readable `text`."""
    if getattr(args, "json", False):
        json.dump(document, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
    else:
        print(text)


def log(message: str) -> None:
    """Progress and logs go to stderr, so stdout stays one JSON document."""
    print(message, file=sys.stderr, flush=True)


def _cmd_find(args: argparse.Namespace) -> int:
    from gtsam_fnlp.nlp import FactoredNLP
    from gtsam_fnlp.registry import find_conflicts

    nlp = FactoredNLP.load(args.nlp)
    conflicts = find_conflicts(nlp, method=args.method, max_conflicts=args.max_conflicts)
    doc = {
        "feasible": conflicts.feasible,
        "method": args.method,
        "solves": conflicts.stats.solves,
        "seconds": conflicts.stats.seconds,
        "conflicts": [c.to_dict(nlp) for c in conflicts],
    }
    lines = [f"{nlp}: {'feasible' if conflicts.feasible else f'{len(conflicts)} minimal conflict(s)'}"]
    for i, c in enumerate(conflicts, 1):
        lines.append(f"conflict {i} ({c.stats.solves} solves, {c.stats.seconds * 1e3:.1f} ms):")
        lines.append("  " + c.describe(nlp).replace("\n", "\n  "))
    lines.append(f"total: {conflicts.stats.solves} NLPs solved in {conflicts.stats.seconds * 1e3:.1f} ms")
    emit(args, doc, "\n".join(lines))
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from collections import Counter

    from gtsam_fnlp.nlp import FactoredNLP

    nlp = FactoredNLP.load(args.nlp)
    vk = Counter(v.kind for v in nlp.variables.values())
    ck = Counter(c.kind for c in nlp.constraints)
    doc = {
        "variables": len(nlp.variables),
        "constraints": len(nlp.constraints),
        "variable_kinds": dict(vk),
        "constraint_kinds": dict(ck),
        "components": len(nlp.connected_components()),
    }
    text = f"{nlp}, {doc['components']} component(s)\nvariable kinds: {dict(vk)}\nconstraint kinds: {dict(ck)}"
    emit(args, doc, text)
    return 0


def _cmd_methods(args: argparse.Namespace) -> int:
    from gtsam_fnlp.registry import available_methods

    methods = available_methods()
    emit(args, {"methods": methods}, "\n".join(methods))
    return 0


def _unavailable(sub: Any, name: str, err: MissingExtraError) -> None:
    """Subcommand `name`, left out of --help, whose run fails with `err` (the extra to install)."""

    def fail(args: argparse.Namespace) -> int:
        raise err

    p = sub.add_parser(name, add_help=False, prefix_chars="\0")  # takes any arguments, as it runs none
    p.add_argument("args", nargs="*")
    p.set_defaults(func=fail)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fnlp", description="Minimal infeasible subgraphs of factor graphs (Factored-NLPs) on GTSAM."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("find", help="find minimal conflicts of a saved Factored-NLP")
    p.add_argument("nlp", help="a file written by FactoredNLP.save")
    p.add_argument("--method", default="quickxplain", help="deletion, quickxplain, or a plugged-in method")
    p.add_argument("--max-conflicts", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_find)

    p = sub.add_parser("info", help="summarise a saved Factored-NLP")
    p.add_argument("nlp")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("methods", help="list the conflict extraction methods available")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_methods)

    added = set()  # one add_parser may add several subcommands, each listed under its own name
    for ep in sorted(entry_points(group=CLI_GROUP), key=lambda e: e.name):
        try:
            if ep.value not in added:
                load_plugin(ep, "this command")(sub)
                added.add(ep.value)
        except MissingExtraError as err:
            _unavailable(sub, ep.name, err)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except FnlpError as err:
        print(f"fnlp {args.command}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"fnlp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
