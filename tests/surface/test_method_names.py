"""One method vocabulary: a name means the same options in `fnlp bench`, `fnlp demo`, the planner and the API,
and `NAME[key=value,...]` is parsed in one place, with a one-line error for what it cannot read."""

from __future__ import annotations

import dataclasses
import functools
import re

import pytest

from gnn.bench import METHODS, method_call
from gnn.method import gnn_options
from gnn.presets import PRESETS, RENAMED, method_spec
from gtsam_fnlp.cli import main
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.records import GraphRecord
from gtsam_fnlp.registry import find_conflicts, get_method, parse_method, split_methods
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from manip_factors.demo import _method as demo_method
from tamp.loop import method_call as plan_method
from tests.learn.test_gnn_alg1 import random_gnn
from tests.manip.test_manip_builder import two_arm_scene

# each "+" label's options as `fnlp bench` ran it, over gnn_method's defaults (every candidate to its reducer)
_ALG1 = {"smaller_tries": 0, "check_narrowed": True, "large_candidate": None}
PLUS_LABELS = {
    "gnn+g1": {**_ALG1, "reduce": "deletion", "narrow": False},
    "gnn+g2": {**_ALG1, "reduce": "quickxplain", "narrow": False},
    "gnn+e": {**_ALG1, "reduce": "expert", "narrow": False},
    "gnn+g1c": {**_ALG1, "reduce": "deletion", "calibrated": True, "narrow": False},
    "gnn+ec": {**_ALG1, "reduce": "expert", "calibrated": True, "narrow": False},
    "gnn+g1o": {**_ALG1, "reduce": "deletion", "by_score": False, "narrow": False},
    "gnn+g1co": {**_ALG1, "reduce": "deletion", "calibrated": True, "by_score": False, "narrow": False},
    "gnn+ecs": {**_ALG1, "reduce": "expert", "calibrated": True, "by_score": True, "narrow": False},
    "gnn+g1n": {**_ALG1, "reduce": "deletion", "narrow": True},
    "gnn+g2n": {**_ALG1, "reduce": "quickxplain", "narrow": True},
    "gnn+en": {**_ALG1, "reduce": "expert", "narrow": True},
    "gnn+g1cn": {**_ALG1, "reduce": "deletion", "calibrated": True, "narrow": True},
    "gnn+ecn": {**_ALG1, "reduce": "expert", "calibrated": True, "narrow": True},
    "gnn+g1ns": {**_ALG1, "reduce": "deletion", "narrow": True, "candidates_by": "size"},
    "gnn+ecns": {**_ALG1, "reduce": "expert", "calibrated": True, "narrow": True, "candidates_by": "size"},
    "gnn+g1nm": {**_ALG1, "reduce": "deletion", "narrow": True, "smaller_tries": 3},
    "gnn+ecnm": {**_ALG1, "reduce": "expert", "calibrated": True, "narrow": True, "smaller_tries": 3},
    "gnn+g1nmc": {
        "reduce": "deletion",
        "narrow": True,
        "smaller_tries": 3,
        "check_narrowed": False,
        "large_candidate": None,
    },
    "gnn+g2nmc": {
        "reduce": "quickxplain",
        "narrow": True,
        "smaller_tries": 3,
        "check_narrowed": False,
        "large_candidate": None,
    },
}


def _runs_with(name: str, options: dict) -> dict:
    """Every option `find_conflicts(method=name, **options)` runs gnn_method with: the API's own binding."""
    extractor = get_method(name)
    preset = extractor.keywords if isinstance(extractor, functools.partial) else {}
    return gnn_options("gnn", **preset, **options)


def test_a_name_gives_the_same_options_in_bench_demo_the_planner_and_the_api() -> None:
    nlp = build_nlp(two_arm_scene(), [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")])
    record = dataclasses.replace(GraphRecord.from_nlp(nlp), conflicts=[[0, 1]])
    assert METHODS == ("deletion", "quickxplain", "expert", "gnn-g1", "gnn-e", "gnn", "oracle")
    for name in PRESETS:
        bench_name, bench_options = method_call(name, record, nlp, model="M")
        assert (bench_name, bench_options) == (name, {"model": "M"})
        assert demo_method(name) == plan_method(name) == (name, {})
        assert _runs_with(name, {}) == gnn_options(name)
    # "gnn" is gnn_method's defaults: gnn+g1nmc, with QuickXplain for candidates over 40 variables
    assert gnn_options("gnn", large_candidate=None) == gnn_options("gnn", **PLUS_LABELS["gnn+g1nmc"])
    assert gnn_options("gnn")["large_candidate"] == 40
    assert gnn_options("gnn-g1") == gnn_options("gnn", **PLUS_LABELS["gnn+g1"])  # the paper's Alg. 1
    assert gnn_options("gnn-e") == gnn_options("gnn", **PLUS_LABELS["gnn+e"])
    spec = "gnn[reduce=expert,narrow=false,smaller_tries=0,check_narrowed=true,large_candidate=none]"
    assert _runs_with(*method_call(spec, record, nlp, model=None)) == gnn_options("gnn-e", model=None)
    assert method_call("oracle", record, nlp, None)[1]["reduce"] == "deletion"  # the lower bound's reducer


def test_every_plus_label_is_refused_naming_the_same_method_in_the_one_spelling(capsys) -> None:
    assert set(RENAMED) == set(PLUS_LABELS)
    for old, new in RENAMED.items():
        with pytest.raises(FnlpError, match=re.escape(f"is spelled '{new}'")) as err:
            method_spec(old)
        assert "\n" not in str(err.value)
        name, options = method_spec(new)
        assert gnn_options(name, **options) == gnn_options("gnn", **PLUS_LABELS[old]), old
    with pytest.raises(SystemExit, match="2"):  # a usage error, before the data is read
        main(["bench", "--data", "nowhere", "--methods", "quickxplain,gnn+e"])
    assert "'gnn-e'" in capsys.readouterr().err


def test_the_option_syntax_parses_values_and_refuses_what_it_cannot_read(capsys) -> None:
    assert parse_method(" gnn-e[calibrated=true, delta_rate=1.5,smaller_tries=2,rounds=none,candidates_by=size] ") == (
        "gnn-e",
        {"calibrated": True, "delta_rate": 1.5, "smaller_tries": 2, "rounds": None, "candidates_by": "size"},
    )
    assert parse_method("quickxplain") == parse_method("quickxplain[]") == ("quickxplain", {})
    assert split_methods("deletion, gnn[reduce=expert,narrow=false],oracle") == [
        "deletion",
        "gnn[reduce=expert,narrow=false]",
        "oracle",
    ]
    for bad, says in (
        ("gnn[colour=red]", "has no option colour"),
        ("gnn[reduce", "malformed method"),
        ("gnn[reduce=expert,,narrow=false]", "malformed option"),
        ("gnn[=x]", "malformed option"),
        ("gnn[narrow=true,narrow=false]", "malformed option"),
        ("gnn[a=b]]", "malformed option"),
        ("nosuch", "unknown conflict method"),
    ):
        with pytest.raises(FnlpError, match=says) as err:
            parse_method(bad)
        assert "\n" not in str(err.value), bad
    with pytest.raises(SystemExit, match="2"):  # a usage error, before the file is read
        main(["find", "any.fnlp", "--method", "gnn[colour=red]"])
    assert "has no option colour" in capsys.readouterr().err


def test_the_presets_are_find_conflicts_methods_and_take_options() -> None:
    nlp = build_nlp(two_arm_scene(), [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")])
    model = random_gnn([nlp])
    for spec in ("gnn-g1", "gnn-e", "gnn-e[narrow=true]"):
        name, options = parse_method(spec)
        found = find_conflicts(nlp, method=name, model=model, **options)
        assert len(found) == 1 and found.method == name, spec
