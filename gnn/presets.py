"""The GNN's method names and how every command line spells a method.

``gnn`` is `gnn.method.gnn_method` with its defaults; ``gnn-g1`` and ``gnn-e`` are the paper's Alg. 1
as printed, with the deletion filter and with the Expert: each infeasible candidate goes to the reducer
whole (no narrowing), no smaller conflict sought first, the narrowed set's own full check, the deletion
filter however large the candidate. Any other
variant is options over one of them, ``gnn[reduce=expert,calibrated=true]`` (`method_spec`); this module
needs no torch, so that a command can tell a GNN method before it loads one.
"""

from __future__ import annotations

from typing import Any

from gtsam_fnlp.errors import UnknownMethodError
from gtsam_fnlp.registry import parse_method

_ALG1 = {"narrow": False, "smaller_tries": 0, "check_narrowed": True, "large_candidate": None}
# method name -> its options over gnn_method's defaults
PRESETS: dict[str, dict[str, Any]] = {
    "gnn": {},
    "gnn-g1": {"reduce": "deletion", **_ALG1},
    "gnn-e": {"reduce": "expert", **_ALG1},
}

# the bench labels of the "+" spelling -> the same method and options in this one (they reduced every candidate,
# however large, with the deletion filter)
RENAMED: dict[str, str] = {
    "gnn+g1": "gnn-g1",
    "gnn+g2": "gnn-g1[reduce=quickxplain]",
    "gnn+e": "gnn-e",
    "gnn+g1c": "gnn-g1[calibrated=true]",
    "gnn+ec": "gnn-e[calibrated=true]",
    "gnn+g1o": "gnn-g1[by_score=false]",
    "gnn+g1co": "gnn-g1[calibrated=true,by_score=false]",
    "gnn+ecs": "gnn-e[calibrated=true,by_score=true]",
    "gnn+g1n": "gnn-g1[narrow=true]",
    "gnn+g2n": "gnn-g1[reduce=quickxplain,narrow=true]",
    "gnn+en": "gnn-e[narrow=true]",
    "gnn+g1cn": "gnn-g1[calibrated=true,narrow=true]",
    "gnn+ecn": "gnn-e[calibrated=true,narrow=true]",
    "gnn+g1ns": "gnn-g1[narrow=true,candidates_by=size]",
    "gnn+ecns": "gnn-e[calibrated=true,narrow=true,candidates_by=size]",
    "gnn+g1nm": "gnn[check_narrowed=true,large_candidate=none]",
    "gnn+ecnm": "gnn[reduce=expert,calibrated=true,check_narrowed=true,large_candidate=none]",
    "gnn+g1nmc": "gnn[large_candidate=none]",
    "gnn+g2nmc": "gnn[reduce=quickxplain,large_candidate=none]",
}


def method_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """`find_conflicts`' method and options for a method as `fnlp bench`, `demo`, `plan` and the experiment take it.

    A label of the "+" spelling is refused with the same method's spelling here, so that no script
    silently runs another method.
    """
    if spec.strip() in RENAMED:
        raise UnknownMethodError(f"method {spec.strip()!r} is spelled {RENAMED[spec.strip()]!r}")
    return parse_method(spec)


def is_gnn(name: str) -> bool:
    """Whether `find_conflicts(method=name)` scores the NLP with a GNN model (so takes `model=`)."""
    return name in PRESETS
