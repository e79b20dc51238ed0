"""The screening oracle: cheap provisional answers, confirmed conflicts, certified feasible answers winning."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from gtsam_fnlp import (
    FactoredNLP,
    FeasibilityOracle,
    RestartConfig,
    SolverConfig,
    VerifyConfig,
    find_conflicts,
    verify_conflict,
)
from gtsam_fnlp.factors import custom_factor, read_vector
from gtsam_fnlp.solver import solve_component
from tests.planted import iso, point2_chain_with_chords


def _stuck_at_start(key: int) -> gtsam.CustomFactor:
    """x² - 2x - 3 = 0 (roots -1 and 3) from x = 1, where its Jacobian vanishes: run 0 cannot move."""
    return custom_factor(
        "Stuck",
        [key],
        [read_vector],
        [1],
        lambda x: (np.array([x[0] ** 2 - 2 * x[0] - 3]), [np.array([[2 * x[0] - 2]])]),
        iso(1),
    )


def _never(key: int) -> gtsam.CustomFactor:
    """x² + 1 = 0: infeasible from every start."""
    return custom_factor(
        "Never", [key], [read_vector], [1], lambda x: (np.array([x[0] ** 2 + 1]), [np.array([[2 * x[0]]])]), iso(1)
    )


def _nlp(*factors: gtsam.CustomFactor) -> FactoredNLP:
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for f in factors:
        g.push_back(f)
    for k in {k for f in factors for k in f.keys()}:
        v.insert(k, np.array([1.0]))
    return FactoredNLP.from_gtsam(g, v)


def test_a_provisional_answer_is_overturned_by_confirmation() -> None:
    nlp = _nlp(_stuck_at_start(1))
    oracle = FeasibilityOracle(nlp, screen=True)
    assert not oracle.is_feasible([1])  # run 0 alone: stuck at the stationary point
    assert oracle.confirm([1]) is False  # the restarts reach a root
    assert oracle.is_feasible([1]) and oracle.known([1]) is True
    assert oracle.witness([1]) is not None
    assert FeasibilityOracle(nlp).is_feasible([1])  # without screening the restarts run at once


def test_a_real_conflict_is_confirmed_and_counted_once() -> None:
    nlp = _nlp(_never(1))
    oracle = FeasibilityOracle(nlp, screen=True)
    assert not oracle.is_feasible([1])
    assert oracle.confirm([1]) is True
    solves = oracle.solves
    assert oracle.confirm([1]) is True and oracle.solves == solves  # a confirmed answer is known
    with oracle.strict():
        assert oracle.known([1]) is False  # confirmed: a full answer, usable without screening


def test_strict_mode_ignores_provisional_answers() -> None:
    nlp = _nlp(_stuck_at_start(1))
    oracle = FeasibilityOracle(nlp, screen=True)
    assert not oracle.is_feasible([1])
    with oracle.strict():
        assert oracle.known([1]) is None
        assert oracle.is_feasible([1])  # a full solve, restarts included
    assert oracle.known([1]) is True  # certified feasible wins afterwards


def test_find_conflicts_reports_a_feasible_graph_whose_first_run_fails() -> None:
    nlp = _nlp(_stuck_at_start(1), _stuck_at_start(2))
    for method in ("deletion", "quickxplain"):
        found = find_conflicts(nlp, method=method)
        assert found.feasible, method


def test_a_fake_conflict_is_passed_over_for_the_real_one() -> None:
    # Variable 1 looks infeasible to run 0 but is not; variable 2 is a real conflict.
    nlp = _nlp(_stuck_at_start(1), _never(2))
    for method in ("deletion", "quickxplain"):
        found = find_conflicts(nlp, method=method, max_conflicts=3)
        assert [c.variables for c in found] == [frozenset({2})], method
        assert verify_conflict(nlp, found[0].variables, witnesses=found.oracle).ok


def test_screening_finds_the_planted_conflicts() -> None:
    nlp, planted = point2_chain_with_chords()
    found = find_conflicts(nlp, method="quickxplain", max_conflicts=5)
    assert {c.variables for c in found} == planted


def test_fresh_subset_starts_keep_the_result_and_cost_solves() -> None:
    nlp, planted = point2_chain_with_chords()
    plain = find_conflicts(nlp, method="quickxplain", max_conflicts=5)
    stronger = FeasibilityOracle(nlp, config=SolverConfig(verify=VerifyConfig(confirm_subsets=2)), screen=True)
    found = find_conflicts(nlp, method="quickxplain", max_conflicts=5, oracle=stronger)
    assert {c.variables for c in found} == planted
    assert found.stats.solves > plain.stats.solves  # each confirmation solved two one-smaller subsets afresh


def test_a_domain_sampler_starts_every_even_restart() -> None:
    nlp = _nlp(_stuck_at_start(1))
    drawn: list[int] = []

    def at_a_root(nlp: FactoredNLP, keys, rng) -> gtsam.Values:
        drawn.append(len(keys))
        v = gtsam.Values()
        v.insert(1, np.array([3.0]))
        return v

    config = SolverConfig(restarts=RestartConfig(sampler=at_a_root))
    assert not solve_component(nlp, [1], config, runs=(0,)).feasible and not drawn
    result = solve_component(nlp, [1], config, runs=(2,))
    assert result.feasible and result.iterations == 0 and drawn == [1]


def _bump(key: int) -> gtsam.CustomFactor:
    """1 - 2 exp(-(x-1)²) = 0 (roots 1 ± 0.83): flat at the start x = 1 and far away, where LM stalls."""

    def residual(x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        e = np.exp(-((x[0] - 1.0) ** 2))
        return np.array([1.0 - 2.0 * e]), [np.array([[4.0 * (x[0] - 1.0) * e]])]

    return custom_factor("Bump", [key], [read_vector], [1], residual, iso(1))


def test_late_restarts_keep_a_useful_scale() -> None:

    from gtsam_fnlp.solver import restart_scale

    nlp = _nlp(_bump(1))
    linear = SolverConfig()
    cycled = linear.replace(restarts={"cycle": 3})
    assert [restart_scale(cycled, r) for r in range(1, 8)] == [0.5, 1.0, 1.5, 0.5, 1.0, 1.5, 0.5]
    assert [restart_scale(linear, r) for r in (1, 2, 30)] == [0.5, 1.0, 15.0]
    assert not solve_component(nlp, [1], cycled, runs=[0]).feasible  # stuck at the start
    late = range(10, 31)
    wins = {
        name: sum(solve_component(nlp, [1], c, runs=[r]).feasible for r in late)
        for name, c in (("cycled", cycled), ("linear", linear))
    }
    assert wins["cycled"] >= len(late) // 3 and wins["cycled"] > 2 * wins["linear"]


def _narrow(key: int) -> gtsam.CustomFactor:
    """1 - 2 exp(-(x-2)²/0.02) = 0 (roots 2 ± 0.118): a narrow basin in a flat plain where LM stalls."""

    def residual(x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        e = np.exp(-((x[0] - 2.0) ** 2) / 0.02)
        return np.array([1.0 - 2.0 * e]), [np.array([[200.0 * (x[0] - 2.0) * e]])]

    return custom_factor("Narrow", [key], [read_vector], [1], residual, iso(1))


def _loose_link(a: int, b: int) -> gtsam.CustomFactor:
    """|x_a - x_b| <= 100 as a hinge: always satisfied, it only joins the two into one component."""

    def residual(xa: np.ndarray, xb: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        return np.zeros(1), [np.zeros((1, 1)), np.zeros((1, 1))]

    return custom_factor("Link", [a, b], [read_vector, read_vector], [1, 1], residual, iso(1))


def _one_stuck_five_narrow() -> FactoredNLP:
    """x1 is stuck at its start; x2..x6 sit on narrow roots that a global restart knocks off."""
    factors = [_stuck_at_start(1), *(_narrow(k) for k in range(2, 7)), *(_loose_link(k, k + 1) for k in range(1, 6))]
    g = gtsam.NonlinearFactorGraph()
    for f in factors:
        g.push_back(f)
    v = gtsam.Values()
    v.insert(1, np.array([1.0]))
    for k in range(2, 7):
        v.insert(k, np.array([2.0 + 0.1177]))
    return FactoredNLP.from_gtsam(g, v)


def test_local_restarts_mend_one_part_and_leave_the_rest() -> None:

    nlp = _one_stuck_five_narrow()
    keys = list(range(1, 7))
    assert nlp.neighborhood([1], 0, keys) == [1] and nlp.neighborhood([1], 2, keys) == [1, 2, 3]
    assert nlp.neighborhood([1], 2, [1, 3]) == [1]  # no walk through a constraint outside G[within]
    config = SolverConfig(restarts=RestartConfig(cycle=3))
    stuck = solve_component(nlp, keys, config, runs=[0])
    assert not stuck.feasible and stuck.worst_constraint == 0
    runs = list(range(1, 11))
    assert not solve_component(nlp, keys, config, runs=runs).feasible  # ten global restarts: none lands
    local = solve_component(nlp, keys, config.replace(restarts={"hops": 0}), runs=runs, stuck=stuck)
    assert local.feasible
    for k in range(2, 7):  # the narrow roots were never touched
        assert abs(local.values.atVector(k)[0] - stuck.values.atVector(k)[0]) < 1e-6


def test_the_oracle_hands_a_screened_failure_to_the_local_restarts() -> None:
    nlp = _one_stuck_five_narrow()
    nlp.config = SolverConfig(restarts=RestartConfig(count=10, cycle=3, hops=0))
    oracle = FeasibilityOracle(nlp, screen=True)
    keys = list(range(1, 7))
    assert not oracle.is_feasible(keys)  # screened: run 0 alone
    with oracle.strict():
        assert oracle.is_feasible(keys)  # restarts 1..10 around x1, from run 0's values
    assert oracle.solves == 2


def test_verification_refutes_a_wrong_infeasible_answer_and_the_search_moves_on() -> None:
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.confirmed import reduce_confirmed

    # x1 is feasible (a root at 3 or -1), x2 never is; x1's infeasible answer is planted, as a run that
    # failed everywhere would leave it. Global restarts move x1 off its stationary start.
    for restarts, expected in ((0, {1}), (4, {2})):
        nlp = _nlp(_stuck_at_start(1), _never(2))
        nlp.config = SolverConfig(restarts=RestartConfig(count=0), verify=VerifyConfig(restarts=restarts))
        oracle = FeasibilityOracle(nlp, screen=True)
        oracle.record([1], False)
        assert reduce_confirmed(oracle, quickxplain, [1, 2]) == frozenset(expected)
    assert oracle.known([1]) is True and oracle.witness([1]) is not None  # refuted, with its witness
    assert oracle.known([1, 3]) is None  # the overturned answer no longer decides supersets
    solves = oracle.solves
    assert oracle.verify([2]) and oracle.solves == solves  # a verified conflict is not solved again


def test_a_domains_verification_starts_refute_what_no_perturbation_tries() -> None:
    """A start the domain names (`SolverConfig.verify.starts`) refutes an infeasible answer after the global
    restarts; with none, or with starts that stay stuck, the answer stands."""
    from gtsam_fnlp.solver import verification_starts

    def at(x: float):
        def starts(nlp: FactoredNLP, keys) -> list[gtsam.Values]:
            v = gtsam.Values(nlp.values)
            for k in keys:
                v.update(k, np.array([x]))
            return [v]

        return starts

    for domain, refuted in ((None, False), (at(1.0), False), (at(2.5), True)):
        nlp = _nlp(_stuck_at_start(1))
        nlp.config = SolverConfig(restarts=RestartConfig(count=0), verify=VerifyConfig(restarts=0, starts=domain))
        oracle = FeasibilityOracle(nlp)
        assert not oracle.is_feasible([1])  # run 0 alone, stuck at its stationary start
        assert len(verification_starts(nlp, [1], nlp.config)) == (domain is not None)
        assert oracle.verify([1]) is not refuted
        assert oracle.known([1]) is (bool(refuted))
    assert oracle.witness([1]) is not None  # refuted, with its witness


def test_verification_starts_are_seeded_by_the_keys_apart_from_the_restarts() -> None:
    from gtsam_fnlp.solver import verification_starts

    nlp = _nlp(_never(1), _never(2))
    config = SolverConfig(verify=VerifyConfig(restarts=3))
    a, b = verification_starts(nlp, [1, 2], config), verification_starts(nlp, [2, 1], config)
    assert len(a) == 3 and all(x.equals(y, 1e-12) for x, y in zip(a, b))
    assert not a[0].equals(nlp.values.extract([1, 2]), 1e-6)
    other = verification_starts(nlp, [1, 2], SolverConfig(seed=1, verify=VerifyConfig(restarts=3)))
    assert not any(x.equals(y, 1e-6) for x, y in zip(a, other))  # the user's seed drives them


def _unsettled_setup(*extra: gtsam.CustomFactor) -> tuple[FactoredNLP, FeasibilityOracle]:
    """x1..x3 each feasible but stuck at the start; the whole of them planted infeasible, as LM would leave it.

    Every conflict a reduction finds among them is refuted by verification, and the planted answer
    on the whole set stands, so the set is infeasible to the oracle yet has no conflict that survives.
    """
    nlp = _nlp(*(_stuck_at_start(k) for k in (1, 2, 3)), _loose_link(1, 2), _loose_link(2, 3), *extra)
    nlp.config = SolverConfig(restarts=RestartConfig(count=0), verify=VerifyConfig(restarts=4))
    oracle = FeasibilityOracle(nlp)
    oracle.record([1, 2, 3], False)
    return nlp, oracle


def test_an_unsettled_candidate_is_passed_over_and_the_whole_graph_raises() -> None:
    import pytest

    from gtsam_fnlp.errors import UnsettledConflictError
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.guided import guided_conflicts

    nlp, oracle = _unsettled_setup()
    scores = {1: 0.1, 2: 0.1, 3: 0.9}  # {1, 2} is the first candidate; {1, 2, 3} comes only at the end
    with pytest.raises(UnsettledConflictError):
        guided_conflicts(nlp, oracle, scores, quickxplain)
    assert oracle.known([1]) is True and oracle.known([2]) is True  # the first candidate's conflicts, refuted
    assert oracle.known([3]) is True  # Alg. 1 went on past the unsettled candidate to the whole graph


def test_alg1_tries_strict_reductions_on_an_unsettled_whole_graph_before_it_gives_up() -> None:
    """A config of no reductions at all leaves every candidate unsettled at once; the whole graph still
    gets `last_resort_strict` strict reductions (the oracle answers in full inside them), its config
    untouched."""

    import pytest

    from gtsam_fnlp.errors import UnsettledConflictError
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.guided import guided_conflicts

    def run(last_resort: int) -> list[tuple[int, bool]]:
        nlp, _ = _unsettled_setup()
        config = nlp.config.replace(policy={"strict_attempts": 0})
        oracle = FeasibilityOracle(nlp, config=config)
        oracle.record([1, 2, 3], False)
        calls: list[tuple[int, bool]] = []

        def spy(o: FeasibilityOracle, candidates: list[int]) -> frozenset[int]:
            calls.append((len(candidates), o.screen))
            return quickxplain(o, candidates)

        with pytest.raises(UnsettledConflictError):  # {1, 2, 3} has no conflict that survives, strict or not
            guided_conflicts(nlp, oracle, {1: 0.1, 2: 0.1, 3: 0.9}, spy, last_resort_strict=last_resort)
        assert oracle.config is config
        return calls

    assert run(0) == []  # no reduction, as the config says
    assert run(2) == [(3, False), (3, False)]  # two strict ones on the whole graph, none on the candidate {1, 2}


def test_the_hitting_set_tree_keeps_its_conflicts_when_a_branch_is_unsettled() -> None:
    from gtsam_fnlp.extract import enumerate_conflicts, quickxplain

    nlp, oracle = _unsettled_setup(_never(0))  # {0} is a real conflict, reduced first; without x0 the rest is unsettled
    found = enumerate_conflicts(oracle, nlp.keys, quickxplain, max_conflicts=3)
    assert [c for c, _ in found] == [frozenset({0})]
    assert oracle.known([1]) is True  # the branch without x4 was reduced, and its conflicts refuted


def _equal(a: int, b: int) -> gtsam.CustomFactor:
    """x_b - x_a = 0."""
    return custom_factor(
        "Equal",
        [a, b],
        [read_vector, read_vector],
        [1, 1],
        lambda xa, xb: (np.array([xb[0] - xa[0]]), [np.array([[-1.0]]), np.array([[1.0]])]),
        iso(1),
    )


def test_a_refuted_conflicts_solution_leads_lm_to_one_of_the_whole_set() -> None:
    """x1 = x2, each stuck at its start: LM fails on the pair and on each one; verification refutes {x1};
    from its root LM pulls x2 along, so the pair is feasible. Without the retry (and without screening's
    multi-start confirmation, which would start from that root too) the pair stays unsettled."""

    import pytest

    from gtsam_fnlp.errors import UnsettledConflictError

    nlp = _nlp(_stuck_at_start(1), _stuck_at_start(2), _equal(1, 2))
    nlp.config = SolverConfig(restarts=RestartConfig(count=0), verify=VerifyConfig(restarts=4))
    found = find_conflicts(nlp, method="quickxplain", oracle=FeasibilityOracle(nlp))
    assert found.feasible and found.oracle.known([1, 2]) is True
    solution = found.oracle.witness([1, 2])
    assert nlp.config.criterion.judge(nlp, list(range(nlp.graph.size())), solution).feasible  # a certificate
    assert found.oracle.solve_from([1, 2], [1]) and found.oracle.solve_from([1, 2], [3]) is True  # known: no solve
    nlp.config = nlp.config.replace(policy={"retry_from_refuted": False})
    with pytest.raises(UnsettledConflictError):
        find_conflicts(nlp, method="quickxplain", oracle=FeasibilityOracle(nlp))


def test_solve_from_needs_a_known_solution_and_records_only_a_success() -> None:
    nlp = _nlp(_stuck_at_start(1), _never(2), _equal(1, 2))
    nlp.config = SolverConfig(restarts=RestartConfig(count=2))
    oracle = FeasibilityOracle(nlp)
    assert oracle.solve_from([1, 2], [1]) is False and oracle.solves == 0  # no solution of G[{x1}] known yet
    assert oracle.is_feasible([1]) and oracle.solves == 1  # a restart reaches a root: a witness
    assert oracle.solve_from([1, 2], [1]) is False and oracle.solves == 2  # x2² + 1 = 0 fails from any start
    assert oracle.known([1, 2]) is None  # the failed run is not taken as an answer


def test_a_large_conflict_gets_more_verification_restarts_and_the_small_ones_first() -> None:
    from gtsam_fnlp.solver import verification_count, verification_starts

    nlp = _nlp(*(_never(k) for k in range(1, 5)))
    config = SolverConfig(verify=VerifyConfig(restarts=3, restarts_large=7, large_conflict=3))
    assert [verification_count(config, n) for n in (1, 3, 4)] == [3, 3, 7]
    # no large count set: as for any set
    assert verification_count(SolverConfig(verify=VerifyConfig(restarts=3)), 100) == 3
    large = verification_starts(nlp, [1, 2, 3, 4], config)
    plain = verification_starts(nlp, [1, 2, 3, 4], SolverConfig(verify=VerifyConfig(restarts=3)))
    assert len(large) == 7 and all(a.equals(b, 1e-12) for a, b in zip(large, plain))  # the same first three
    assert len(verification_starts(nlp, [1, 2, 3], config)) == 3


def test_an_unsettled_set_without_strict_reductions_says_how_to_try_them() -> None:

    import pytest

    from gtsam_fnlp.errors import UnsettledConflictError
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.confirmed import reduce_confirmed

    nlp, _ = _unsettled_setup()
    oracle = FeasibilityOracle(nlp, config=nlp.config.replace(policy={"strict_attempts": 0}), screen=True)
    oracle.record([1, 2, 3], False)
    with pytest.raises(UnsettledConflictError, match=r"strict_attempts=2"):
        reduce_confirmed(oracle, quickxplain, [1, 2, 3])
    _, strict = _unsettled_setup()  # with the core's strict reductions the message has no such hint
    with pytest.raises(UnsettledConflictError) as err:
        reduce_confirmed(strict, quickxplain, [1, 2, 3])
    assert "strict_attempts" not in str(err.value)


def _root_search(nlp: FactoredNLP, keys: list[int], solve) -> bool:
    """A domain search that knows where the roots are: every variable at 3, the set solved from there."""
    start = gtsam.Values()
    for k in keys:
        start.insert(k, np.array([3.0]))
    return solve(keys, start) is not None


def test_a_set_the_domain_search_solves_is_feasible_not_unsettled() -> None:

    import pytest

    from gtsam_fnlp.errors import UnsettledConflictError
    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.confirmed import reduce_confirmed

    nlp, _ = _unsettled_setup()
    config = nlp.config.replace(policy={"search": _root_search})
    oracle = FeasibilityOracle(nlp, config=config)
    oracle.record([1, 2, 3], False)  # LM's answer on the whole set, as in the unsettled case
    assert reduce_confirmed(oracle, quickxplain, [1, 2, 3]) is None  # the search's solution: feasible after all
    witness = oracle.witness([1, 2, 3])
    assert oracle.known([1, 2, 3]) is True and witness is not None
    assert nlp.config.criterion.judge(nlp, list(range(nlp.graph.size())), witness).feasible  # a certificate

    def useless(nlp: FactoredNLP, keys: list[int], solve) -> bool:
        return False

    failing = FeasibilityOracle(nlp, config=nlp.config.replace(policy={"search": useless}))
    failing.record([1, 2, 3], False)
    with pytest.raises(UnsettledConflictError, match="the domain's search"):
        reduce_confirmed(failing, quickxplain, [1, 2, 3])


def test_solve_start_solves_each_component_and_keeps_one_witness() -> None:
    import pytest

    nlp = _nlp(_stuck_at_start(1), _stuck_at_start(2))  # two components
    oracle = FeasibilityOracle(nlp)
    start = gtsam.Values()
    for k in (1, 2):
        start.insert(k, np.array([-1.0]))
    assert oracle.solve_start([1, 2], start) and oracle.solves == 2
    witness = oracle.witness([1, 2])
    assert [float(witness.atVector(k)[0]) for k in (1, 2)] == pytest.approx([-1.0, -1.0])
    stuck = FeasibilityOracle(nlp)
    assert stuck.solve_start([1], nlp.values) is False and stuck.known([1]) is None  # a failed start is no answer


def test_the_first_refuted_conflict_sends_the_whole_problem_to_the_domain_search_once() -> None:

    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.guided import guided_conflicts

    def run(on_refutation: bool) -> tuple[list, list[tuple[int, ...]], FeasibilityOracle]:
        nlp, _ = _unsettled_setup()
        calls: list[tuple[int, ...]] = []

        def counting(nlp: FactoredNLP, keys: list[int], solve) -> bool:
            calls.append(tuple(keys))
            return _root_search(nlp, keys, solve)

        config = nlp.config.replace(policy={"search": counting, "search_on_refutation": on_refutation})
        oracle = FeasibilityOracle(nlp, config=config)
        oracle.record([1, 2, 3], False)
        # {1, 2} is the first candidate; reduced as it is, though it holds most of the problem
        found = guided_conflicts(nlp, oracle, {1: 0.1, 2: 0.1, 3: 0.9}, quickxplain, search_share=None)
        return found, calls, oracle

    found, calls, oracle = run(True)
    assert found == [] and calls == [(1, 2, 3)]  # one search, on the whole problem, at the first refutation
    witness = oracle.witness([1, 2, 3])
    assert (
        witness is not None
        and oracle.nlp.config.criterion.judge(oracle.nlp, list(range(oracle.nlp.graph.size())), witness).feasible
    )
    early = oracle.solves
    found, calls, late = run(False)
    assert found == [] and calls == [(1, 2, 3)] and late.solves > early  # without it: after more reductions (7 vs 14)


def test_a_set_holding_most_of_the_problem_goes_to_the_domain_search_before_its_reduction() -> None:

    from gtsam_fnlp.extract import quickxplain
    from gtsam_fnlp.extract.guided import guided_conflicts

    nlp, _ = _unsettled_setup()
    calls: list[tuple[int, ...]] = []

    def counting(nlp: FactoredNLP, keys: list[int], solve) -> bool:
        calls.append(tuple(keys))
        return _root_search(nlp, keys, solve)

    oracle = FeasibilityOracle(nlp, config=nlp.config.replace(policy={"search": counting}))
    oracle.record([1, 2, 3], False)
    assert guided_conflicts(nlp, oracle, {1: 0.1, 2: 0.1, 3: 0.9}, quickxplain) == []
    assert calls[0] == (1, 2)  # the first candidate, 2 of 3 variables, searched before any reduction
    witness = oracle.witness([1, 2])
    assert witness is not None and nlp.config.criterion.judge(nlp, nlp.induced_constraints([1, 2]), witness).feasible


def test_a_failed_search_of_most_of_the_problem_hands_the_reducer_the_set_where_it_stalled() -> None:

    from gtsam_fnlp.extract import deletion_filter
    from gtsam_fnlp.extract.guided import guided_conflicts

    nlp = _nlp(_never(1), _loose_link(1, 2), _loose_link(2, 3), _loose_link(3, 4))

    def first_two(nlp: FactoredNLP, keys: list[int], solve) -> bool:
        """A search that grows the set from its first two variables and fails there."""
        return solve(keys[:2], nlp.values) is not None and solve(keys, nlp.values) is not None

    reduced: list[frozenset[int]] = []

    def recording(oracle: FeasibilityOracle, candidates) -> frozenset[int] | None:
        reduced.append(frozenset(candidates))
        return deletion_filter(oracle, candidates)

    oracle = FeasibilityOracle(nlp, config=nlp.config.replace(policy={"probe": first_two}))
    found = guided_conflicts(nlp, oracle, {1: 0.1, 2: 0.1, 3: 0.1, 4: 0.9}, recording, narrow=False)
    assert [c for c, _ in found] == [frozenset({1})]
    assert reduced[0] == frozenset({1, 2})  # not the candidate {1, 2, 3}: 3 of the 4 variables


def test_a_conflict_the_domain_search_solves_fails_its_verification() -> None:

    nlp = _nlp(*(_stuck_at_start(k) for k in (1, 2)), _loose_link(1, 2))
    # no restart: only the search can refute
    config = SolverConfig(restarts=RestartConfig(count=0), verify=VerifyConfig(restarts=0))
    for search, verified in ((_root_search, False), (None, True)):
        oracle = FeasibilityOracle(nlp, config=config.replace(verify={"search": search}))
        oracle.record([1, 2], False)  # LM's answer
        assert oracle.verify([1, 2]) is verified
        assert oracle.known([1, 2]) is (not verified)  # refuted: feasible, with the search's witness


def _plain_search(nlp: FactoredNLP, keys: list[int], solve) -> bool:
    """A domain search with nothing of its own to try: the set from the initial values."""
    return solve(keys, nlp.values) is not None


def test_a_failed_search_solve_is_tried_again_with_a_refuted_set_at_its_solution() -> None:
    """x1 = x2 with x1 stuck at its start: from the initial values no run moves. Once {x1} is refuted (a restart
    solves it), the search's solve of the pair runs again from its start with x1 at that solution, and LM pulls x2
    along; without a refuted set the same search fails, and is not run again until a set is refuted inside it."""
    nlp = _nlp(_stuck_at_start(1), _equal(1, 2))
    nlp.config = SolverConfig(restarts=RestartConfig(count=0))

    oracle = FeasibilityOracle(nlp, screen=True)
    assert not oracle.search([1, 2], _plain_search)
    solves = oracle.solves
    assert not oracle.search([1, 2], _plain_search) and oracle.solves == solves  # nothing new to start from

    assert not oracle.is_feasible([1]) and not oracle.confirm([1])  # provisional, then refuted by a restart
    assert oracle.search([1, 2], _plain_search)  # run again: a set was refuted inside where it stalled
    witness = oracle.witness([1, 2])
    assert witness is not None and nlp.config.criterion.judge(nlp, [0, 1], witness).feasible


def _at(key: int, target: float) -> gtsam.CustomFactor:
    """x = target."""
    return custom_factor(
        "At", [key], [read_vector], [1], lambda x: (np.array([x[0] - target]), [np.array([[1.0]])]), iso(1)
    )


def test_a_refuted_start_takes_the_rest_from_every_solved_set_that_still_gives_some() -> None:
    """{1} refuted inside {1..5}; solved sets {2,3,4}, {3,4,6} and {5}, in that order of overlap with {2..5}. After
    {2,3,4}, {3,4,6} gives nothing new, and x5 must still come from {5}'s solution (2.0), not stay at its initial 1.0."""
    nlp = _nlp(_stuck_at_start(1), _equal(2, 3), _equal(3, 4), _equal(4, 6), _at(5, 2.0))
    nlp.config = SolverConfig(restarts=RestartConfig(count=0))
    oracle = FeasibilityOracle(nlp, screen=True)
    assert not oracle.is_feasible([1]) and not oracle.confirm([1])  # refuted by a verification restart
    for solved in ([2, 3, 4], [3, 4, 6], [5]):
        assert oracle.is_feasible(solved)

    (start,) = oracle._refuted_start(frozenset({1, 2, 3, 4, 5}))
    assert start.atVector(5)[0] == pytest.approx(2.0, abs=1e-6)
    assert start.atVector(1)[0] == pytest.approx(oracle.witness([1]).atVector(1)[0])
