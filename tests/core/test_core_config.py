"""SolverConfig by concern: `replace` changes fields of any concern and names a misspelt one."""

from __future__ import annotations

import pytest

from gtsam_fnlp import ExtractionPolicy, LMConfig, RestartConfig, SolverConfig, VerifyConfig


def test_replace_changes_only_the_named_fields_of_each_concern() -> None:
    base = SolverConfig(restarts=RestartConfig(count=5, hops=1), seed=3)
    changed = base.replace(lm={"max_iterations": 50}, restarts={"count": 0}, seed=4)
    assert changed.lm == LMConfig(max_iterations=50)
    assert changed.restarts == RestartConfig(count=0, hops=1)  # hops kept: a dict changes fields, not the concern
    assert changed.verify == VerifyConfig() and changed.policy == ExtractionPolicy() and changed.seed == 4
    assert base.restarts.count == 5 and base.lm.max_iterations == 100  # frozen: the original is untouched
    whole = base.replace(policy=ExtractionPolicy(strict_attempts=0))  # a concern's new value replaces it whole
    assert whole.policy == ExtractionPolicy(strict_attempts=0)


def test_a_misspelt_field_names_its_concern() -> None:
    with pytest.raises(TypeError, match=r"RestartConfig has no field counts"):
        SolverConfig().replace(restarts={"counts": 0})
