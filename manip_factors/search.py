"""A plan solved keyframe by keyframe: manipulation's search before a set is called unsettled (`SolverConfig.policy.search`).

LM on a whole plan from the warm start can stall where the plan, grown one keyframe at a time, solves. Prefix
0..t starts from the solution of 0..t-1 with keyframe t's new variables at the plan's warm start; where one run
from there fails, from the previous keyframe's configurations (the robots stay where they were), then with the
blocks held at t turned to their other grasp faces, then with each hold that reaches t turned back to its pick
(a grasp chosen steps earlier is first tested where the block is placed or handed over), all discrete choices a
Gaussian restart almost never makes; then from `REDRAWS` Gaussian redraws of keyframe t's variables alone (the
earlier keyframes kept as solved), and from `ARM_DRAWS` configurations of the robots acting at t drawn within
their joint limits (other IK branches). A prefix that no start solves ends the search, the set as undecided as it
was, or with backtracking sends it back to the keyframe before, to that keyframe's next start
(`backtracking_search`)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from itertools import islice

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP
from gtsam_fnlp.solver import SearchSolve as Solve
from gtsam_fnlp.solver import keys_digest
from gtsam_fnlp.values import perturbed
from manip_factors.restarts import QUARTER_TURNS, held, quarter_turned
from manip_factors.robot import panda_arm

ARM_DRAWS = 6  # configurations of keyframe t's acting robots drawn within their joint limits: other IK branches
REDRAWS = 6  # Gaussian redraws of a keyframe's variables, std cycling through 1, 2, 3 x the config's perturbation
# Starts a keyframe gets in `grown_search`, the probe. Its list grows by six per hold (three turns from each of two
# bases), and each start is a solve of the whole prefix: on 46 plans the probe's keyframes that solve did so by their
# fifth start, while one that none solved tried 26 (python bench/studies/bench_probe_starts.py, docs/verification.md).
PROBE_STARTS = 8


def keyframe_search(
    nlp: FactoredNLP,
    keys: Sequence[int],
    solve: Solve,
    thorough: bool = True,
    backtracks: int = 0,
    starts_per_keyframe: int | None = None,
) -> bool:
    """True iff G[keys] is solved prefix by prefix of its keyframes (`Search`, the module's doc).

    Not `thorough` (`grown_search`), a prefix gets no Gaussian redraws: only the solved keyframes with the new one at
    the warm start, with the robots where they were, and with the held blocks turned. `starts_per_keyframe` caps the
    starts each prefix gets, in their order (None: all of them). With `backtracks` > 0, a
    keyframe that no start solves sends the search back to the keyframe before it, which goes on to its next start
    (an earlier choice, a grasp face say, can make a later step impossible), that many times in all.
    """
    steps = {k: nlp.variables[k].meta.get("step") for k in keys}
    if any(s is None for s in steps.values()):
        return False  # not a plan: no keyframes to grow it by
    frames = sorted(set(steps.values()))
    left = backtracks
    fresh = False  # after a first backtrack every solve runs from its start: the sets on record hold the old choice

    def grow(i: int, solution: gtsam.Values) -> bool:
        """Keyframes i.. solved on top of `solution`, the prefix before them."""
        nonlocal left, fresh
        if i == len(frames):
            return True
        prefix = sorted(k for k in keys if steps[k] <= frames[i])
        new = [k for k in prefix if steps[k] == frames[i]]
        for start in islice(_starts(nlp, prefix, new, solution, steps, thorough), starts_per_keyframe):
            found = solve(prefix, start, fresh)
            if found is None:
                continue
            if grow(i + 1, found.extract(prefix)):
                return True
            if left <= 0:
                return False
            left, fresh = left - 1, True
        return False

    return grow(0, gtsam.Values())


# `backtracking_search`'s returns in all: through an oracle that already ran the greedy search on +Actions 9600003,
# 2 do not settle it and 4 do (tests/manip/test_manip_search.py); each one costs solves (docs/verification.md).
BACKTRACKS = 4


def backtracking_search(nlp: FactoredNLP, keys: Sequence[int], solve: Solve) -> bool:
    """The keyframe search with `BACKTRACKS` returns to earlier keyframes: the search of a whole plan or an unsettled set.

    A plan's warm start and its greedy growth fix each keyframe's discrete choices one by one; a handover's grasp,
    say, can leave the block unplaceable a step later, and only another choice at that handover solves the plan.
    """
    return keyframe_search(nlp, keys, solve, backtracks=BACKTRACKS)


def _starts(
    nlp: FactoredNLP, prefix: list[int], new: list[int], solution: gtsam.Values, steps: dict[int, int], thorough: bool
) -> Iterator[gtsam.Values]:
    """Starts of G[prefix]: the earlier keyframes at `solution`, keyframe t's variables as each alternative has them."""
    start = nlp.values.extract(prefix)
    start.update(solution)
    yield start
    latest = {}  # (kind, entity) -> the key of its latest solved keyframe
    for k in sorted(solution.keys(), key=lambda k: steps.get(k, -1)):
        v = nlp.variables[k]
        latest[v.kind, v.meta.get("entity")] = k
    moved = gtsam.Values(start)
    robots = 0
    for k in new:
        v = nlp.variables[k]
        earlier = latest.get((v.kind, v.meta.get("entity")))
        if v.kind == "robot_q" and earlier is not None:
            moved.update(k, solution.atVector(earlier))
            robots += 1
    if robots:
        yield moved
    bases = (start, moved) if robots else (start,)
    grasps = [k for k in new if nlp.variables[k].kind == "object_rel" and held(nlp, k)]
    for base in bases:
        yield from _turned(base, grasps)
    for hold in _holds(nlp, prefix, steps, steps[new[0]]):
        if hold != grasps:
            for base in bases:
                yield from _turned(base, hold)
    if not thorough:
        return
    rng = np.random.default_rng([nlp.config.seed, keys_digest(prefix)])
    for r in range(REDRAWS):
        yield perturbed(start, new, nlp.config.restarts.perturbation * (1 + r % 3), rng)
    arms = _acting(nlp, new)
    if not arms:
        return
    arm = panda_arm()
    for _ in range(ARM_DRAWS):
        drawn = gtsam.Values(start)
        for k in arms:
            drawn.update(k, rng.uniform(arm.lower, arm.upper))
        yield drawn


def _turned(base: gtsam.Values, grasps: list[int]) -> Iterator[gtsam.Values]:
    """`base` with the relative poses `grasps` turned to each other grasp face, all alike."""
    for quarters in QUARTER_TURNS if grasps else ():
        turned = gtsam.Values(base)
        for k in grasps:
            turned.update(k, quarter_turned(turned.atPose3(k), quarters))
        yield turned


def _holds(nlp: FactoredNLP, prefix: list[int], steps: dict[int, int], t: int) -> list[list[int]]:
    """The holds of the blocks held at keyframe t or t-1, each its grasps up to t, then (with more) all of them.

    A hold's relative poses are equal from its pick on (`Equal`), so its grasp face is one choice, made at the pick
    and first tested where the block is placed or handed over, maybe steps later: turned over the whole hold.
    """
    at: dict[tuple[str, int], int] = {}  # (entity, step) -> the object's relative pose there
    for k in prefix:
        if nlp.variables[k].kind == "object_rel":
            at[str(nlp.variables[k].meta.get("entity")), steps[k]] = k
    holds: list[list[int]] = []
    seen: set[int] = set()
    for (entity, last), key in sorted(at.items(), key=lambda item: -item[0][1]):
        if last < t - 1 or key in seen or not held(nlp, key):
            continue
        hold = [key]
        while (before := at.get((entity, last - len(hold)))) is not None and _equal(nlp, hold[-1], before):
            hold.append(before)
        seen.update(hold)
        holds.append(sorted(hold))
    return holds + [sorted(seen)] if len(holds) > 1 else holds


def _equal(nlp: FactoredNLP, a: int, b: int) -> bool:
    """An `Equal` constraint ties the relative poses `a` and `b`: one hold, or one placement, across keyframes."""
    return any(nlp.constraints[i].kind == "Equal" and b in nlp.constraints[i].keys for i in nlp.constraints_of(a))


def _acting(nlp: FactoredNLP, new: list[int]) -> list[int]:
    """Keyframe t's robots that hold, take or give up a block there: a gripper's PoseDiff or Kin reads them."""
    return [
        k
        for k in new
        if nlp.variables[k].kind == "robot_q"
        and any(nlp.constraints[i].kind in ("PoseDiffGripper", "KinGripper") for i in nlp.constraints_of(k))
    ]


def grown_search(nlp: FactoredNLP, keys: Sequence[int], solve: Solve) -> bool:
    """The keyframe search without its Gaussian redraws, at most `PROBE_STARTS` starts a keyframe: the probe
    (`SolverConfig.policy.probe`), a search of most of a plan that must stay cheap where the plan is infeasible.

    A conflict's earlier keyframes are feasible without its last, so growing it from their solution costs a few
    short solves. It lets through fakes that the thorough search solves by a redraw (docs/verification.md).
    """
    return keyframe_search(nlp, keys, solve, thorough=False, starts_per_keyframe=PROBE_STARTS)
