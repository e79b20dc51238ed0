"""`fnlp`: the command line. Core subcommands live here; domains add theirs via entry points.

A package above the core adds a subcommand by declaring, in the entry-point group
``gtsam_fnlp.cli`` under the subcommand's name, a function ``add_parser(subparsers) -> None``
that registers an argparse subparser whose defaults carry ``func=callable(args) -> int``
(one function that adds several is listed under each name, and called once); one whose import or
``add_parser`` raises is left out with one warning line on stderr. Every subcommand that reports
results takes ``--json`` and then prints exactly one JSON document on stdout.

Every parser is an `ArgumentParser` (subparsers inherit its class): `--help` shows each option's
default, and a usage error is one line ``fnlp CMD: error: ...`` with exit code 2. Numeric options
take their ``type=`` from the helpers here (`positive_int`, `probability`, ...), which check the
same rules (`gtsam_fnlp.checks`) as the API. A user's error while a command runs (an `FnlpError`,
or a file that cannot be read or written) is one line ``fnlp CMD: error: ...`` with exit code 1.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from importlib.metadata import EntryPoint
from pathlib import Path
from typing import Any, NoReturn

from gtsam_fnlp.checks import NON_NEGATIVE, NON_NEGATIVE_INT, POSITIVE, POSITIVE_INT, PROBABILITY, UNIT_INTERVAL, Rule
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.extras import MissingExtraError, PluginError, load_plugin, plugins

CLI_GROUP = "gtsam_fnlp.cli"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default in --help, except where there is none to show (None, a flag's False)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False or action.default == []:
            return action.help
        return super()._get_help_string(action)


class ArgumentParser(argparse.ArgumentParser):
    """`fnlp`'s parser: defaults in --help; a usage error is the one line ``PROG: error: ...`` and exit code 2."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def arg_type(rule: Rule) -> Callable[[str], Any]:
    """An argparse ``type=`` that parses a number and checks it against `rule`."""

    def parse(text: str) -> Any:
        try:
            value = rule.parse(text)
        except ValueError:
            value = None
        if value is None or not rule.accepts(value):
            raise argparse.ArgumentTypeError(f"must be {rule}, got {text!r}")
        return value

    return parse


positive_int = arg_type(POSITIVE_INT)
non_negative_int = arg_type(NON_NEGATIVE_INT)
positive_float = arg_type(POSITIVE)
non_negative_float = arg_type(NON_NEGATIVE)
probability = arg_type(PROBABILITY)  # in (0, 1): a confidence
unit_interval = arg_type(UNIT_INTERVAL)  # in [0, 1]: a threshold on a probability, a fraction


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


def script_command(name: str) -> str:
    """How to run console script `name` (rerun, fnlp): its name when it is on PATH, else its path beside this Python."""
    beside = Path(sys.executable).parent / name
    if shutil.which(name) or not beside.exists():
        return name
    try:
        return str(beside.relative_to(Path.cwd()))
    except ValueError:
        return str(beside)


def progress(message: str) -> None:
    """A stage of a long command, on stderr when that is a terminal: a script's stderr holds its errors alone."""
    if sys.stderr.isatty():
        log(message)


def solve_progress(
    name: str, every: float = 5.0, say: Callable[[str], None] = log, clock: Callable[[], float] = time.monotonic
) -> Callable[[Any, int], None]:
    """A `FeasibilityOracle.on_solve` that says, at most every `every` seconds, how many NLPs are solved so far and the
    largest of them: a long extraction is seen to work."""
    last, largest = clock(), 0

    def report(oracle: Any, size: int) -> None:
        nonlocal last, largest
        largest = max(largest, size)
        now = clock()
        if now - last >= every:
            last = now
            say(f"{name}: {oracle.solves} NLPs solved in {oracle.seconds:.1f} s, the largest of {largest} variables")

    return report


def _cmd_find(args: argparse.Namespace) -> int:
    from gtsam_fnlp.io import load_nlp
    from gtsam_fnlp.registry import default_oracle, find_conflicts, parse_method

    nlp = load_nlp(args.nlp)
    progress(f"fnlp find: {nlp}: up to {args.max_conflicts} conflict(s) with {args.method} ...")
    method, options = parse_method(args.method)
    oracle = default_oracle(nlp)
    if sys.stderr.isatty():
        oracle.on_solve = solve_progress("fnlp find")
    conflicts = find_conflicts(nlp, method=method, max_conflicts=args.max_conflicts, oracle=oracle, **options)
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

    from gtsam_fnlp.io import load_nlp

    nlp = load_nlp(args.nlp)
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
    from gtsam_fnlp.registry import available_methods, method_needs

    methods = available_methods()
    needs = {m: method_needs(m) for m in methods if method_needs(m)}
    lines = [m + (f"  (find_conflicts only: needs {needs[m]})" if m in needs else "") for m in methods]
    emit(args, {"methods": methods, "find": [m for m in methods if m not in needs], "needs": needs}, "\n".join(lines))
    return 0


def find_method(spec: str) -> str:
    """`fnlp find --method`: a method spec (`registry.parse_method`) the NLP alone lets run, checked now; one that
    needs an option only the API passes, an unknown one or option, or one whose extra is missing is a usage error."""
    from gtsam_fnlp.registry import available_methods, method_needs, parse_method

    try:
        name, _ = parse_method(spec)
    except FnlpError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    needs = method_needs(name)
    if needs:
        runs = ", ".join(m for m in available_methods() if not method_needs(m))
        raise argparse.ArgumentTypeError(
            f"method {name!r} needs {needs}, which only find_conflicts() takes; fnlp find runs: {runs}"
        )
    return spec


def _unavailable(sub: Any, name: str, err: FnlpError) -> None:
    """Subcommand `name`, left out of --help, whose run fails with `err` (the extra to install, the plug-in's bug)."""

    def fail(args: argparse.Namespace) -> int:
        raise err

    if name in sub.choices:  # another plug-in's subcommand of that name stays
        return
    p = sub.add_parser(name, add_help=False, prefix_chars="\0")  # takes any arguments, as it runs none
    p.add_argument("args", nargs="*")
    p.set_defaults(func=fail)


def build_parser() -> argparse.ArgumentParser:
    from gtsam_fnlp import __version__

    parser = ArgumentParser(
        prog="fnlp", description="Minimal infeasible subgraphs of factor graphs (Factored-NLPs) on GTSAM."
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("find", help="find minimal conflicts of a saved Factored-NLP")
    p.add_argument("nlp", help="a file written by gtsam_fnlp.save_nlp")
    p.add_argument(
        "--method",
        type=find_method,
        default="quickxplain",
        help="deletion, quickxplain, or a plugged-in method (fnlp methods lists them), "
        "with options as NAME[key=value,...], e.g. gnn[reduce=expert,narrow=false]",
    )
    p.add_argument("--max-conflicts", type=positive_int, default=1, metavar="N", help="stop after N minimal conflicts")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_find)

    p = sub.add_parser("info", help="summarise a saved Factored-NLP")
    p.add_argument("nlp", help="a file written by gtsam_fnlp.save_nlp")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("methods", help="list the conflict extraction methods available")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd_methods)

    _add_plugins(sub)
    return parser


def _add_plugins(sub: Any) -> None:
    """Each ``gtsam_fnlp.cli`` entry point's subcommands. One whose extra is missing is left out of --help and,
    run, names the extra; a broken one (its import or its add_parser raises) too, with one warning line."""
    added: set[str] = set()  # one add_parser may add several subcommands, each listed under its own name
    broken: dict[str, PluginError] = {}
    for ep in plugins(CLI_GROUP).values():
        if ep.value in added:
            continue
        err = broken.get(ep.value) or _add_plugin(sub, ep)
        if err is None:
            added.add(ep.value)
            continue
        if isinstance(err, PluginError) and ep.value not in broken:
            broken[ep.value] = err
            print(f"fnlp: warning: {' '.join(str(err).split())}; its subcommands are left out", file=sys.stderr)
        _unavailable(sub, ep.name, err)


def _add_plugin(sub: Any, ep: EntryPoint) -> MissingExtraError | PluginError | None:
    """Let `ep`'s add_parser add its subcommands to `sub`; the error that keeps them out, if any."""
    try:
        add = load_plugin(ep, "this command")
    except (MissingExtraError, PluginError) as err:
        return err
    before = set(sub.choices)
    try:
        add(sub)
    except Exception as err:
        _drop(sub, set(sub.choices) - before)
        return PluginError(
            f"plug-in {ep.name!r} ({ep.value}) fails to add its subcommands: {type(err).__name__}: {err}"
        )
    return None


def _drop(sub: Any, names: set[str]) -> None:
    """Take subcommands `names` (and their --help lines) out of `sub` again."""
    for name in names:
        del sub.choices[name]
    sub._choices_actions[:] = [a for a in sub._choices_actions if a.dest not in names]


def dispatch(args: argparse.Namespace) -> int:
    """Run the subcommand `args` selects; a user's error is one line ``fnlp CMD: error: ...`` and exit code 1."""
    try:
        return int(args.func(args) or 0)
    except FnlpError as err:
        return _fail(args, str(err))
    except BrokenPipeError:  # stdout's reader left (`fnlp ... | head`): nothing more to say to anyone
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except OSError as err:  # a file to read or write: a missing folder, no permission, a full disk
        return _fail(args, f"{err.filename}: {err.strerror}" if err.filename and err.strerror else str(err))
    except KeyboardInterrupt:
        print(f"fnlp {args.command}: interrupted", file=sys.stderr)
        return 130


def _fail(args: argparse.Namespace, message: str) -> int:
    print(f"fnlp {args.command}: error: {' '.join(message.split())}", file=sys.stderr)
    return 1


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return dispatch(args)


if __name__ == "__main__":
    sys.exit(main())
