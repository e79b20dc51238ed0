"""Save and load a Factored-NLP as one JSON document.

Format ``gtsam-fnlp/1``::

    {"format": "gtsam-fnlp/1",
     "variables":   [{"key", "kind", "name", "features": [...], "meta": {...}}, ...],
     "constraints": [{"index", "kind", "keys": [...], "name", "tolerance", "meta": {...}}, ...],
     "meta": {...},
     "graph":  gtsam's own serialization of the NonlinearFactorGraph, or null,
     "values": gtsam's serialization of the initial Values,
     "builder": null or {"name": ..., "spec": {...}}}

GTSAM cannot serialize Python `CustomFactor`s. A domain whose graphs hold them stores the
data it builds them from instead: it sets ``nlp.meta["builder"] = {"name", "spec"}`` and
registers a function ``spec -> FactoredNLP`` under that name (`register_builder`, or the
entry-point group ``gtsam_fnlp.builders``), which `load_nlp` calls to rebuild the graph.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp.errors import FileFormatError, FnlpError
from gtsam_fnlp.extras import plugin
from gtsam_fnlp.files import atomic_write
from gtsam_fnlp.nlp import Constraint, FactoredNLP, Variable
from gtsam_fnlp.records import GraphRecord

FORMAT = "gtsam-fnlp/1"
BUILDER_GROUP = "gtsam_fnlp.builders"

Builder = Callable[[dict[str, Any]], FactoredNLP]
_BUILDERS: dict[str, Builder] = {}


def register_builder(name: str, builder: Builder) -> None:
    """Let `load_nlp` rebuild NLPs whose ``meta["builder"]["name"]`` is `name`."""
    _BUILDERS[name] = builder


def _builder(name: str) -> Builder:
    if name not in _BUILDERS:
        found = plugin(BUILDER_GROUP, name, f"builder {name!r}")
        if found is not None:
            register_builder(name, found)
    if name not in _BUILDERS:
        raise FileFormatError(f"no builder registered as {name!r} to rebuild this NLP's factors")
    return _BUILDERS[name]


def to_document(nlp: FactoredNLP) -> dict[str, Any]:
    """The NLP as a JSON-ready dict."""
    builder = nlp.meta.get("builder")
    try:
        graph = nlp.graph.serialize()
    except RuntimeError:
        if builder is None:
            raise FileFormatError(
                "this graph holds factors GTSAM cannot serialize (Python CustomFactors) and its "
                "NLP names no builder in meta['builder'] to rebuild them"
            ) from None
        graph = None
    return {
        "format": FORMAT,
        "variables": [
            {"key": v.key, "kind": v.kind, "name": v.name, "features": v.features.tolist(), "meta": dict(v.meta)}
            for v in nlp.variables.values()
        ],
        "constraints": [
            {
                "index": c.index,
                "kind": c.kind,
                "keys": list(c.keys),
                "name": c.name,
                "tolerance": c.tolerance,
                "meta": dict(c.meta),
            }
            for c in nlp.constraints
        ],
        "meta": {k: v for k, v in nlp.meta.items() if k != "builder"},
        "graph": graph,
        "values": nlp.values.serialize(),
        "builder": builder,
    }


def from_document(doc: dict[str, Any]) -> FactoredNLP:
    """Rebuild an NLP from `to_document`'s dict, validating it on the way."""
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise FileFormatError(f"not a {FORMAT} document (format: {found!r})")
    for name in ("graph", "values"):
        if not isinstance(doc.get(name, ""), str) and not (name == "graph" and doc[name] is None):
            raise FileFormatError(
                f"malformed {FORMAT} document: {name!r} must be GTSAM's serialization text, "
                f"got {type(doc[name]).__name__}"
            )
    try:
        if doc["graph"] is None:
            builder = doc.get("builder") or {}
            nlp = _builder(builder.get("name", ""))(builder.get("spec", {}))
        else:
            graph = gtsam.NonlinearFactorGraph()
            graph.deserialize(doc["graph"])
            values = gtsam.Values()
            values.deserialize(doc["values"])
            variables = [
                Variable(int(v["key"]), v["kind"], np.asarray(v["features"], dtype=np.float64), v["name"], v["meta"])
                for v in doc["variables"]
            ]
            constraints = [
                Constraint(
                    int(c["index"]), c["kind"], tuple(int(k) for k in c["keys"]), c["name"], c["tolerance"], c["meta"]
                )
                for c in doc["constraints"]
            ]
            nlp = FactoredNLP(graph, values, variables, constraints, meta=doc["meta"])
    except FnlpError:
        raise
    except (KeyError, TypeError, ValueError) as err:
        first_line = str(err).strip().split("\n")[0]  # pybind's TypeErrors go on to list every overload
        raise FileFormatError(
            f"malformed {FORMAT} document: missing or bad field ({type(err).__name__}: {first_line})"
        ) from err
    except RuntimeError as err:
        raise FileFormatError(f"corrupt GTSAM serialization in {FORMAT} document: {err}") from err
    return nlp


def save_nlp(nlp: FactoredNLP, path: str | Path) -> None:
    """Write `nlp` to `path` as one JSON document; atomically (a crash mid-write never leaves a truncated file at `path`), with the umask's mode."""
    atomic_write(Path(path), json.dumps(to_document(nlp)).encode())


def read_text(path: str | Path, what: str = f"a {FORMAT} file") -> str:
    """The UTF-8 text of `path`, or `FileFormatError` naming it: missing, a folder, unreadable, or binary."""
    try:
        return Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise FileFormatError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise FileFormatError(f"{path}: is a folder, not {what}") from None
    except PermissionError:
        raise FileFormatError(f"{path}: permission denied") from None
    except UnicodeDecodeError as err:
        raise FileFormatError(f"{path}: not {what} (binary data at byte {err.start}, not UTF-8 text)") from None


def load_nlp(path: str | Path) -> FactoredNLP:
    """Read a file written by `save_nlp`; every error names the file."""
    text = read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise FileFormatError(f"{path}: not valid JSON ({err})") from err
    try:
        return from_document(doc)
    except FnlpError as err:
        raise _named(err, path) from err


def _named(err: FnlpError, path: str | Path) -> FnlpError:
    """`err` of the same class, its message led by the file it is about."""
    try:
        return type(err)(f"{path}: {err}")
    except TypeError:  # a subclass whose constructor takes more than a message
        return FileFormatError(f"{path}: {err}")


def rebuild_record(record: GraphRecord) -> FactoredNLP:
    """A dataset record's NLP, rebuilt from its saved builder spec by the installed builder.

    What benchmarking, minimality checks and feature refreshes need; a record without a spec is refused."""
    builder = record.meta.get("builder")
    if not builder:
        raise FileFormatError("this record names no builder in meta['builder'] to rebuild its NLP from")
    return from_document({"format": FORMAT, "graph": None, "builder": builder})
