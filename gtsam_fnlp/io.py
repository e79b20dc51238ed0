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
entry-point group ``gtsam_fnlp.builders``), which `load` calls to rebuild the graph.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.nlp import Constraint, FactoredNLP, Variable
from gtsam_fnlp.records import GraphRecord

FORMAT = "gtsam-fnlp/1"
BUILDER_GROUP = "gtsam_fnlp.builders"

Builder = Callable[[dict[str, Any]], FactoredNLP]
_BUILDERS: dict[str, Builder] = {}


def register_builder(name: str, builder: Builder) -> None:
    """Let `load` rebuild NLPs whose ``meta["builder"]["name"]`` is `name`."""
    _BUILDERS[name] = builder


def _builder(name: str) -> Builder:
    if name not in _BUILDERS:
        for ep in entry_points(group=BUILDER_GROUP):
            if ep.name == name:
                register_builder(name, ep.load())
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
            {"index": c.index, "kind": c.kind, "keys": list(c.keys), "name": c.name,
             "tolerance": c.tolerance, "meta": dict(c.meta)}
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
                Constraint(int(c["index"]), c["kind"], tuple(int(k) for k in c["keys"]), c["name"],
                           c["tolerance"], c["meta"])
                for c in doc["constraints"]
            ]
            nlp = FactoredNLP(graph, values, variables, constraints, meta=doc["meta"])
    except (KeyError, TypeError) as err:
        raise FileFormatError(f"malformed {FORMAT} document: missing or bad field {err}") from err
    except RuntimeError as err:
        raise FileFormatError(f"corrupt GTSAM serialization in {FORMAT} document: {err}") from err
    return nlp


def save(nlp: FactoredNLP, path: str | Path) -> None:
    """Write atomically: a crash mid-write never leaves a truncated file at `path`."""
    path = Path(path)
    doc = to_document(nlp)
    fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def load(path: str | Path) -> FactoredNLP:
    """Read a file written by `save`."""
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise FileFormatError(f"{path}: not valid JSON ({err})") from err
    return from_document(doc)


def rebuild_record(record: GraphRecord) -> FactoredNLP:
    """A dataset record's NLP, rebuilt from its saved builder spec by today's code.

    What benchmarking, minimality checks and feature refreshes need; a record without a spec is refused."""
    builder = record.meta.get("builder")
    if not builder:
        raise FileFormatError("this record names no builder in meta['builder'] to rebuild its NLP from")
    return from_document({"format": FORMAT, "graph": None, "builder": builder})
