"""Domain restarts for manipulation NLPs: other IK branches and other grasp faces, not noise on everything.

Measured on 15 labelled conflicts of Train NLPs, 20 starts each: Gaussian perturbation of every
variable solved 7 of them at least once, this sampler 9, and each found some the other missed,
so `SolverConfig(restarts=RestartConfig(sampler=restart_sampler))` takes every other restart from here. It is an
option, not the default: with it, labelling's fake-conflict share by `bench/bench_labels.py`
(whose attack is Gaussian) was not lower on the NLPs measured.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP
from manip_factors.constraints import pose_diff_gripper
from manip_factors.robot import Robot, panda_arm
from manip_factors.warmstart import ik, ik_seeds


def restart_sampler(nlp: FactoredNLP, keys: Sequence[int], rng: np.random.Generator) -> gtsam.Values:
    """The initial values with each robot configuration drawn uniformly within its joint limits
    and each gripper-held relative pose turned by a random multiple of 90° about the block's z
    (one turn per block, so the keyframes of one hold stay alike)."""
    arm = panda_arm()
    start = gtsam.Values(nlp.values)
    turns: dict[str, int] = {}  # quarter turns per block
    for k in keys:
        variable = nlp.variables[k]
        if variable.kind == "robot_q":
            start.update(k, rng.uniform(arm.lower, arm.upper))
        elif variable.kind == "object_rel" and held(nlp, k):
            entity = str(variable.meta.get("entity"))
            if entity not in turns:
                turns[entity] = int(rng.integers(4))
            start.update(k, quarter_turned(start.atPose3(k), turns[entity]))
    return start


QUARTER_TURNS = (1, 2, 3)  # the other grasp faces about a block's vertical axis


def grasp_turns(nlp: FactoredNLP, keys: Sequence[int], aim: bool = True) -> list[gtsam.Values]:
    """Verification starts (`SolverConfig.verify.starts`): the initial values with the grasps of the blocks held in
    G[keys] turned by a quarter, a half and three quarters about the block's z, all blocks alike, then (with more
    than one block) each block alone; the arms stay at their warm start, for LM to follow the grasp. Then, with
    `aim`, the same turns with each arm that poses a turned block in G[keys] aimed at it by IK (`arms_aimed`), from
    each of `AIM_SEEDS`.

    Why: the warm start aims each gripper at one grasp face, and a Gaussian restart almost never turns a grasp by
    90°. An obstacle beside that face made LM call picks infeasible that another face solves: of the labelled
    conflicts of the held-out every-conflict sets labelled without them, these starts solved 6 of 91 (Train), 16 of 76
    (+Blocks), 8 of 62 (+Robots) and 10 of 101 (+Actions) (`bench/tools/verify_labels.py --relabel`, docs/results.md).
    Where the other face needs the arm in another configuration, LM from the old one follows neither: two labelled
    conflicts that the attack proves feasible are solved from a turn with the arm aimed (docs/verification.md).
    """
    blocks: dict[str, list[int]] = {}  # each held block's relative poses in G[keys]
    for k in sorted(keys):
        if nlp.variables[k].kind == "object_rel" and held(nlp, k):
            blocks.setdefault(str(nlp.variables[k].meta.get("entity")), []).append(k)
    if not blocks:
        return []
    groups = [sorted(k for ks in blocks.values() for k in ks)] + (list(blocks.values()) if len(blocks) > 1 else [])
    initial = nlp.values.extract(sorted(keys))
    turns: list[tuple[gtsam.Values, list[int]]] = []  # each start and the keys it turned
    for group in groups:
        for quarters in QUARTER_TURNS:
            start = gtsam.Values(initial)
            for k in group:
                start.update(k, quarter_turned(start.atPose3(k), quarters))
            turns.append((start, group))
    starts = [start for start, _ in turns]
    poses = gripper_poses(nlp, keys) if aim else []
    for seed in AIM_SEEDS if poses else ():
        aimed = (_aimed(poses, start, group, seed) for start, group in turns)
        starts += [start for start in aimed if start is not None]
    return starts


# Where `arms_aimed`'s IK starts: the arm's configuration in the start, and its neutral pose with the base joint
# turned toward the gripper (`warmstart.ik_seeds`'s second), which can end on another IK branch. Each aimed start
# costs verification an LM run: on 27 labelled conflicts verification took 1.075x the seconds (docs/verification.md).
AIM_SEEDS = ("start", "toward")
# An aim counts where IK reaches the gripper pose: its error (0.5 Σ (r/σ)²) at most the level at which every row is
# within one σ, the constraints' tolerance. Reached aims end near 1e-17, unreached ones above 1e3 (ad hoc).
REACHED = 0.5


# A block posed in a gripper: (X, q, x, robot) of a PoseDiff or Kin with a gripper parent, X = base ∘ FK(q) ∘ x.
GripperPose = tuple[int, int, int, Robot]


def gripper_poses(nlp: FactoredNLP, keys: Sequence[int]) -> list[GripperPose]:
    """The constraints of G[keys] that pose a block in a gripper (their pure function is `pose_diff_gripper`)."""
    out = []
    for i in nlp.induced_constraints(set(keys)):
        residual = getattr(nlp.terms.get(i), "residual", None)
        if getattr(residual, "func", None) is pose_diff_gripper:
            X, q, x = nlp.constraints[i].keys
            out.append((X, q, x, residual.keywords["robot"]))
    return out


def arms_aimed(
    nlp: FactoredNLP, keys: Sequence[int], start: gtsam.Values, turned: Sequence[int], seed: str = "start"
) -> gtsam.Values | None:
    """`start` with each arm configuration that poses a block through a `turned` grasp in G[keys]
    (`gripper_poses`) solved by IK for that block at that grasp, from `seed` (one of `AIM_SEEDS`), where the IK
    reaches it; None when no arm is aimed. An arm posing two turned blocks is aimed at the first. An arm that cannot
    reach the block at that grasp is left where it was: an LM run from there costs verification as much as one from
    the plain turn, and a plan beyond an arm's reach (the demo's) gains nothing."""
    if seed not in AIM_SEEDS:
        raise ValueError(f"unknown IK seed {seed!r}; known: {', '.join(AIM_SEEDS)}")
    return _aimed(gripper_poses(nlp, keys), start, turned, seed)


def _aimed(poses: Sequence[GripperPose], start: gtsam.Values, turned: Sequence[int], seed: str) -> gtsam.Values | None:
    """`arms_aimed` over the gripper poses of G[keys], found once for all of a conflict's turns and seeds."""
    turned_keys = set(turned)
    aimed = gtsam.Values(start)
    moved: set[int] = set()
    for X, q, x, robot in poses:
        if x not in turned_keys or q in moved:
            continue
        target = start.atPose3(X).compose(start.atPose3(x).inverse())  # the gripper where the turned grasp has it
        first = start.atVector(q) if seed == "start" else ik_seeds(robot, target, robot.arm.neutral)[1]
        configuration, error = ik(robot, target, first)
        if error <= REACHED:
            aimed.update(q, configuration)
            moved.add(q)
    return aimed if moved else None


def quarter_turned(grasp: gtsam.Pose3, quarters: int) -> gtsam.Pose3:
    """A block's pose in the gripper turned by `quarters` × 90° about the block's own z: another grasp face."""
    return grasp.compose(gtsam.Pose3(gtsam.Rot3.Yaw(quarters * np.pi / 2), np.zeros(3)))


def held(nlp: FactoredNLP, key: int) -> bool:
    """The relative pose of an object in a gripper (its PoseDiff or a Grasp reads it)."""
    return any(nlp.constraints[i].kind in ("PoseDiffGripper", "Grasp") for i in nlp.constraints_of(key))
