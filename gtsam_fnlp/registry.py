"""`find_conflicts` and the registry through which extractors above the core plug in.

Built-in methods: "deletion" and "quickxplain". Packages above the core (the GNN's "gnn",
manipulation's "expert") register theirs with `register_method` or, so that they load on
first use, through the entry-point group ``gtsam_fnlp.methods``. The core never imports them.

Every command line names a method as ``NAME`` or ``NAME[key=value,...]`` (`parse_method`): the
options are `find_conflicts`' keyword arguments, e.g. ``gnn[reduce=expert,narrow=false]``.
"""

from __future__ import annotations

import inspect
import re
import time
from typing import TYPE_CHECKING, Any, Protocol

from gtsam_fnlp.checks import POSITIVE_INT, check
from gtsam_fnlp.conflicts import Conflict, ConflictList, ConflictStats
from gtsam_fnlp.errors import BadArgumentError, UnknownMethodError
from gtsam_fnlp.extract import deletion_filter, enumerate_conflicts, quickxplain
from gtsam_fnlp.extract.confirmed import Reducer
from gtsam_fnlp.extract.guided import guided_conflicts, labelled_conflict
from gtsam_fnlp.extras import plugin, plugins
from gtsam_fnlp.oracle import FeasibilityOracle

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP

ENTRY_POINT_GROUP = "gtsam_fnlp.methods"


class Extractor(Protocol):
    """A conflict extraction method: each conflict of `nlp` found through `oracle`, with its cost."""

    def __call__(
        self, nlp: FactoredNLP, oracle: FeasibilityOracle, max_conflicts: int, **options: Any
    ) -> list[tuple[frozenset[int], ConflictStats]]: ...


_METHODS: dict[str, Extractor] = {}
_NEEDS: dict[str, str] = {}  # method -> the option it cannot run without, as find_conflicts takes it


def register_method(name: str, extractor: Extractor, needs: str | None = None) -> None:
    """Make `find_conflicts(nlp, method=name)` call `extractor`; `needs`: the option it cannot run without."""
    _METHODS[name] = extractor
    if needs:
        _NEEDS[name] = needs
    else:
        _NEEDS.pop(name, None)


def method_needs(name: str) -> str | None:
    """The option `find_conflicts(nlp, method=name)` cannot run without ("scores=..."); None: the NLP suffices.

    `fnlp find`, which has the NLP alone, does not offer the methods that need one.
    """
    return _NEEDS.get(name)


def reducer_method(reduce: Reducer) -> Extractor:
    """An extractor that enumerates conflicts of the whole graph with a single-conflict reducer."""

    def extractor(
        nlp: FactoredNLP, oracle: FeasibilityOracle, max_conflicts: int, **options: Any
    ) -> list[tuple[frozenset[int], ConflictStats]]:
        if options:
            raise TypeError(f"unexpected option(s): {', '.join(sorted(options))}")
        return enumerate_conflicts(oracle, nlp.keys, reduce, max_conflicts)

    return extractor


REDUCERS: dict[str, Reducer] = {"deletion": deletion_filter, "quickxplain": quickxplain}
for _name, _reduce in REDUCERS.items():
    register_method(_name, reducer_method(_reduce))


REDUCER_GROUP = "gtsam_fnlp.reducers"  # entry points: name -> factory(nlp) -> Reducer (e.g. "expert")


def reducer(name: str | Reducer, nlp: FactoredNLP | None = None) -> Reducer:
    """A single-conflict reducer: built-in by name, a domain's through its entry point, or as given."""
    if callable(name):
        return name
    if name in REDUCERS:
        return REDUCERS[name]
    build = plugin(REDUCER_GROUP, name, f"reducer {name!r}")
    if build is not None:
        if nlp is None:
            raise ValueError(f"reducer {name!r} is built for one NLP: pass it")
        return build(nlp)
    known = sorted(set(REDUCERS) | set(plugins(REDUCER_GROUP, available=True)))
    raise UnknownMethodError(f"unknown reducer {name!r}; known: {', '.join(known)}")


def _guided(
    nlp: FactoredNLP,
    oracle: FeasibilityOracle,
    max_conflicts: int,
    scores: Any = None,
    reduce: str | Reducer = "quickxplain",
    **options: Any,
) -> list[tuple[frozenset[int], ConflictStats]]:
    """`method="guided"`: Alg. 1 on caller-given scores (`scores`: key → probability of feasible)."""
    if scores is None:
        raise TypeError(f"method='guided' needs {_NEEDS['guided']}")
    missing = [k for k in nlp.keys if k not in scores]
    if missing:
        raise ValueError(f"scores lack {len(missing)} variable(s), e.g. key {missing[0]}")
    return guided_conflicts(nlp, oracle, scores, reducer(reduce, nlp), max_conflicts, **options)


def _labelled(
    nlp: FactoredNLP,
    oracle: FeasibilityOracle,
    max_conflicts: int,
    label: Any = None,
    reduce: str | Reducer = "quickxplain",
    **options: Any,
) -> list[tuple[frozenset[int], ConflictStats]]:
    """`method="oracle"`: one Solve and one Reduce on a labelled conflict (`label`: its keys)."""
    if label is None:
        raise TypeError(f"method='oracle' needs {_NEEDS['oracle']}")
    return labelled_conflict(nlp, oracle, frozenset(label), reducer(reduce, nlp))


register_method("guided", _guided, needs="scores={key: probability the variable is feasible}")
register_method("oracle", _labelled, needs="label=<the keys of a known minimal conflict>")


def get_method(name: str) -> Extractor:
    """The extractor registered as `name`, loading its entry point on first use.

    `MissingExtraError` (its message: the pip command) when the method's extra is not installed.
    """
    if name not in _METHODS:
        found = plugin(ENTRY_POINT_GROUP, name, f"method {name!r}")
        if found is not None:
            register_method(name, found)
    if name not in _METHODS:
        raise UnknownMethodError(f"unknown conflict method {name!r}; known: {', '.join(available_methods())}")
    return _METHODS[name]


def available_methods() -> list[str]:
    """Names `find_conflicts` accepts: registered ones and the entry points whose extras are installed."""
    return sorted(set(_METHODS) | set(plugins(ENTRY_POINT_GROUP, available=True)))


_SPEC = re.compile(r"([A-Za-z0-9_.-]+)(?:\[(.*)\])?")
_OPTION = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=([^=\[\]]*)")
SPEC_SYNTAX = "NAME or NAME[key=value,...], e.g. gnn[reduce=expert,narrow=false]"


def option_value(text: str) -> Any:
    """An option's value as a method spec writes it: true/false, none, an int, a float, or the text itself."""
    word = text.strip()
    if word.lower() in ("true", "false", "none"):
        return {"true": True, "false": False, "none": None}[word.lower()]
    for kind in (int, float):
        try:
            return kind(word)
        except ValueError:
            pass
    return word


def method_options(name: str) -> list[str] | None:
    """The options `find_conflicts(nlp, method=name)` takes (its extractor's keyword parameters); None: any."""
    params = list(inspect.signature(get_method(name)).parameters.values())[3:]
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    return [p.name for p in params]


def parse_method(spec: str) -> tuple[str, dict[str, Any]]:
    """`find_conflicts`' method and options for a method spec, ``NAME`` or ``NAME[key=value,...]``.

    The one syntax of every command's method options; the name must be available and each option one the
    method takes, else a one-line `FnlpError`.
    """
    match = _SPEC.fullmatch(spec.strip())
    if match is None:
        raise BadArgumentError(f"malformed method {spec!r}; write {SPEC_SYNTAX}")
    name, inside = match.group(1), match.group(2)
    options: dict[str, Any] = {}
    for part in inside.split(",") if inside and inside.strip() else []:
        option = _OPTION.fullmatch(part.strip())
        if option is None or option.group(1) in options:
            raise BadArgumentError(f"malformed option {part.strip()!r} in method {spec!r}; write {SPEC_SYNTAX}")
        options[option.group(1)] = option_value(option.group(2))
    known = method_options(name)
    unknown = sorted(set(options) - set(known)) if known is not None else []
    if unknown:
        raise BadArgumentError(
            f"method {name!r} has no option {', '.join(unknown)}; its options: {', '.join(known or []) or 'none'}"
        )
    return name, options


def split_methods(text: str) -> list[str]:
    """Comma-separated method specs, split at the commas outside brackets: "gnn[reduce=expert,narrow=false],oracle"."""
    specs, depth, start = [], 0, 0
    for i, char in enumerate(text):
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            specs.append(text[start:i].strip())
            start = i + 1
    specs.append(text[start:].strip())
    return [s for s in specs if s]


def default_oracle(nlp: FactoredNLP) -> FeasibilityOracle:
    """The oracle `find_conflicts` makes when given none: screening, with the NLP's own config.

    Make it yourself and pass it as `oracle=` to keep its solve count when the call raises.
    """
    return FeasibilityOracle(nlp, screen=True)


def find_conflicts(
    nlp: FactoredNLP,
    method: str = "quickxplain",
    max_conflicts: int = 1,
    *,
    oracle: FeasibilityOracle | None = None,
    **options: Any,
) -> ConflictList:
    """Up to `max_conflicts` minimal infeasible subgraphs of `nlp`; empty when it is feasible.

    Every conflict is a variable-induced subgraph: its `variables` (gtsam keys) and the
    `constraints` (factor indices) they induce, with the NLPs solved to find it. The list's
    `.stats` covers the whole call, including the solve that proves a feasible NLP feasible.
    """
    check("max_conflicts", max_conflicts, POSITIVE_INT)
    extractor = get_method(method)
    oracle = oracle or default_oracle(nlp)
    before = oracle.stats()
    start = time.perf_counter()
    found = extractor(nlp, oracle, max_conflicts, **options)
    seconds = time.perf_counter() - start
    conflicts = [Conflict(frozenset(v), frozenset(nlp.induced_constraints(v)), stats, method) for v, stats in found]
    return ConflictList(conflicts, ConflictStats(oracle.solves - before.solves, seconds), method, oracle)
