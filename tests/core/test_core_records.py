"""GraphRecord: the array view of a labelled Factored-NLP that learning and datasets use."""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_fnlp import find_conflicts
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.io import rebuild_record
from gtsam_fnlp.records import GraphRecord
from tests.planted import two_disjoint_conflicts


def test_record_of_a_labelled_nlp() -> None:
    nlp, planted = two_disjoint_conflicts()
    conflicts = find_conflicts(nlp, max_conflicts=10)
    rec = GraphRecord.from_nlp(nlp, [c.variables for c in conflicts])
    assert rec.num_variables == len(nlp) and rec.feasible is False
    assert rec.constraint_kinds == [c.kind for c in nlp.constraints]
    keys = nlp.keys
    assert [tuple(keys[i] for i in vs) for vs in rec.constraint_vars] == [c.keys for c in nlp.constraints]
    in_conflict = set().union(*planted)
    np.testing.assert_array_equal(rec.labels, [0.0 if k in in_conflict else 1.0 for k in keys])
    c = rec.conflicts[0]
    assert rec.induced_constraints(c) == sorted(nlp.induced_constraints([keys[i] for i in c]))


def test_feasible_record_is_all_ones() -> None:
    nlp, _ = two_disjoint_conflicts()
    rec = GraphRecord.from_nlp(nlp, [])
    assert rec.feasible is True and rec.labels.min() == 1.0


def test_a_record_without_a_builder_spec_cannot_be_rebuilt() -> None:
    nlp, _ = two_disjoint_conflicts()
    record = GraphRecord.from_nlp(nlp)  # a plain GTSAM graph: no builder, so nothing to rebuild it from
    with pytest.raises(FileFormatError, match=r"names no builder in meta\['builder'\]"):
        rebuild_record(record)
