"""Bad input gets a clear error that names the problem."""

from __future__ import annotations

import json

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import (
    FactoredNLP,
    FileFormatError,
    JacobianShapeError,
    MalformedGraphError,
    UnknownMethodError,
    find_conflicts,
    load_nlp,
    save_nlp,
)
from gtsam_fnlp.factors import custom_factor, read_vector
from tests.planted import iso, point2_chain_with_chords, two_disjoint_conflicts


def test_nan_values_are_named() -> None:
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    v.insert(7, gtsam.Pose3(gtsam.Rot3(), np.array([np.nan, 0.0, 0.0])))
    g.add(gtsam.PriorFactorPose3(7, gtsam.Pose3(), iso(6)))
    with pytest.raises(MalformedGraphError, match="NaN or inf at: 7"):
        FactoredNLP.from_gtsam(g, v)


def test_factor_key_without_value_is_named() -> None:
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    v.insert(1, gtsam.Point2(0, 0))
    g.add(gtsam.BetweenFactorPoint2(1, gtsam.symbol("x", 3), gtsam.Point2(1, 0), iso(2)))
    with pytest.raises(MalformedGraphError, match="x3 that have no value"):
        FactoredNLP.from_gtsam(g, v)


def test_empty_graph() -> None:
    with pytest.raises(MalformedGraphError, match="empty"):
        FactoredNLP.from_gtsam(gtsam.NonlinearFactorGraph(), gtsam.Values())


def test_not_a_graph() -> None:
    with pytest.raises(MalformedGraphError, match="NonlinearFactorGraph"):
        FactoredNLP.from_gtsam([], gtsam.Values())  # type: ignore[arg-type]


def test_unknown_method_lists_known_ones() -> None:
    nlp, _ = point2_chain_with_chords()
    with pytest.raises(UnknownMethodError, match=r"'nope'.*deletion.*quickxplain"):
        find_conflicts(nlp, method="nope")
    with pytest.raises(ValueError, match="max_conflicts"):
        find_conflicts(nlp, max_conflicts=0)


def test_wrong_jacobian_shape_names_the_factor() -> None:
    factor = custom_factor("Skewed", [1], [read_vector], [2], lambda x: (x, [np.eye(3)]), iso(2))
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.push_back(factor)
    v.insert(1, np.zeros(2))
    with pytest.raises(JacobianShapeError, match=r"Skewed: Jacobian 0 has shape \(3, 3\), expected \(2, 2\)"):
        FactoredNLP.from_gtsam(g, v).solve()


def test_save_load_round_trip(tmp_path) -> None:
    nlp, planted = two_disjoint_conflicts()
    path = tmp_path / "nlp.json"
    save_nlp(nlp, path)
    back = load_nlp(path)
    assert [c.keys for c in back.constraints] == [c.keys for c in nlp.constraints]
    assert [v.kind for v in back.variables.values()] == [v.kind for v in nlp.variables.values()]
    assert {c.variables for c in find_conflicts(back, max_conflicts=5)} == planted


def test_corrupt_file_is_refused_and_custom_factors_need_a_builder(tmp_path) -> None:
    nlp, _ = point2_chain_with_chords()
    path = tmp_path / "nlp.json"
    save_nlp(nlp, path)
    doc = json.loads(path.read_text())
    path.write_text(path.read_text()[:-40])
    with pytest.raises(FileFormatError, match="not valid JSON"):
        load_nlp(path)
    doc["graph"] = "22 serialization::archive garbage"
    path.write_text(json.dumps(doc))
    with pytest.raises(FileFormatError, match="corrupt GTSAM serialization"):
        load_nlp(path)
    path.write_text(json.dumps({"format": "other/9"}))
    with pytest.raises(FileFormatError, match="other/9"):
        load_nlp(path)

    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.push_back(custom_factor("Id", [1], [read_vector], [2], lambda x: (x, [np.eye(2)]), iso(2)))
    v.insert(1, np.zeros(2))
    target = tmp_path / "custom.json"
    with pytest.raises(FileFormatError, match="CustomFactors"):
        save_nlp(FactoredNLP.from_gtsam(g, v), target)
    assert not target.exists()
