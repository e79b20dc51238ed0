"""Action sequence + scene → the manipulation Factored-NLP of paper §V (Fig. 5).

Keyframe t = 0..T holds, per robot r, its configuration q[r]@t and, per movable object o,
its absolute pose X[o]@t and its pose x[o]@t relative to its parent (a table's top frame,
a robot's gripper, or another object). Constraints:

- Ref: x[o]@0 is the object's start pose on its table; q[r]@0 is the robot's home.
- PoseDiff: X[o]@t = parent@t ∘ x[o]@t, for every object at every keyframe.
- Equal: x[o]@t = x[o]@t-1 when o's parent did not change at t (built-in Between).
- Kin (kinematic switch at t): X[o]@t = old parent@t ∘ x[o]@t-1 — the object moved with its
  old parent up to the switch, so its absolute pose is continuous across it.
- Grasp on x[o]@t when a robot takes o at t; Pos on x[o]@t when o is put on a support at t.
- JointLimits on every q; collision hinges between every pair of bodies at every keyframe,
  except pairs in contact by the plan (a held object and its gripper, a resting object and its
  support) and pairs of objects both still at their start poses (the scene already keeps those).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_fnlp import (
    Constraint,
    ExtractionPolicy,
    FactoredNLP,
    LMConfig,
    RestartConfig,
    SolverConfig,
    Variable,
    VerifyConfig,
)
from gtsam_fnlp.factors import Term
from manip_factors import factors as F
from manip_factors.actions import Action, Parent, simulate
from manip_factors.constraints import COLLISION_MARGIN
from manip_factors.features import FEATURE_DIM, VarClass, features
from manip_factors.geometry import bounding_radius, box
from manip_factors.kinds import KIN_OF
from manip_factors.reach import counted_reach_errors
from manip_factors.restarts import grasp_turns
from manip_factors.robot import Robot
from manip_factors.scene import Scene
from manip_factors.search import backtracking_search, grown_search, keyframe_search
from manip_factors.warmstart import home_config, plan_start

BUILDER_NAME = "manip"


@dataclass(frozen=True)
class Keys:
    """gtsam keys of the manipulation variables: symbol(char, 100·t + entity index)."""

    robots: tuple[str, ...]
    objects: tuple[str, ...]

    def q(self, robot: str, t: int) -> int:
        return gtsam.symbol("q", 100 * t + self.robots.index(robot))

    def X(self, obj: str, t: int) -> int:
        return gtsam.symbol("X", 100 * t + self.objects.index(obj))

    def x(self, obj: str, t: int) -> int:
        return gtsam.symbol("x", 100 * t + self.objects.index(obj))


class _NLPWriter:
    """Accumulates factors with their kind, name and metadata, in graph order.

    A Python term is kept beside its factor, in the batch of its keyframe: a solve evaluates a
    keyframe's terms in one callback, sharing each configuration's kinematics among them.
    """

    def __init__(self) -> None:
        self.graph = gtsam.NonlinearFactorGraph()
        self.constraints: list[Constraint] = []
        self.terms: dict[int, Term] = {}

    def add(
        self, item: gtsam.NonlinearFactor | Term, kind: str, step: int, entities: tuple[str, ...], label: str
    ) -> None:
        index = self.graph.size()
        if isinstance(item, Term):
            self.terms[index] = item
            factor = item.factor()
        else:
            factor = item
        self.graph.push_back(factor)
        keys = tuple(int(k) for k in factor.keys())
        meta = {"step": step, "entities": list(entities)}
        batch = step if isinstance(item, Term) else None
        self.constraints.append(Constraint(index, kind, keys, f"{label}@{step}", meta=meta, batch=batch))


# Local restarts (one hop around the worst constraint). With three conflicts per NLP they cut the
# provably fake labels of the held-out Train set from 21 of 36 to 17 of 31 and labelling time by 15 %
# (bench/bench_labels.py --local). A conflict must then also fail 12 global
# restarts (`verify.restarts`): local restarts miss the solutions far from a failed run. A conflict of
# more than 8 variables must fail 40 (`verify.restarts_large`): those were most of the fake labels left.
#
# Stall rule: a run stops when its error fell by less than 2 % over the last 5 iterations (the core's
# default is 0.1 % over 10). On 1292 LM runs of Train and +Blocks labellings, every run that reached
# the criterion had fallen by at least 7.5 % over every 5 iterations; runs that fail spend most of
# their iterations on a plateau. It labelled 20 of 20 NLPs with the very same conflicts, 1.58x
# (Train) and 1.33x (+Blocks) faster (bench/bench_label_speed.py --variants stall_10_0.1pct stall_5_2pct
# --settings train blocks --n 10 --max-solves 100).
#
# Damping: lambda follows each step's gain ratio (Nielsen's rule, `adaptive_lambda`) instead of GTSAM's
# fixed factor of 10. Labelling 16 NLPs of each setting both ways in one process took 1.25x (Train), 3.2x
# (+Blocks), 1.5x (+Robots) and 4.1x (+Actions) less time, with 8 NLPs skipped instead of 13
# (bench/bench_label_speed.py --variants lm_fixed lm_adaptive --n 8 --max-solves 100 at --seed 4000000 and
# 5000000; Marquardt's diagonal damping on top, lm_adaptive_diagonal, helped less on the first seeds).
# The labels are as trustworthy: bench/bench_labels.py --local --plans proves 3 of 33 held-out Train conflicts
# feasible (3 of 34 with the fixed factor) and 6 of 19 +Blocks ones (5 of 19).
#
# No strict reductions (`strict_attempts=0`): after three screened reductions whose conflicts were all
# refuted, a plan is unsettled and skipped, not reduced twice more on full answers (each solve with its
# restarts). Labelling 80 NLPs both ways with the independent attack on every conflict (bench/bench_label_speed.py
# --variants default screened_only --n 10 --max-solves 100 --attack, --seed 6000000 and 7000000): 1.3-2.9x
# less time per setting; 26 conflicts with 1 proved fake against 31 with 5: of the 5 conflicts only the strict
# reductions found, 4 were fake.
#
# Three confirmation restarts, not the core's 30 (`confirm_restarts`): a conflict found on screened answers is
# confirmed by LM from each one-smaller subset's witness and three perturbed starts before it is verified. With
# 30, 10 and 3, QuickXplain, GNN+g1n, GNN+ecn and the Oracle returned the very same conflict on all 48 NLPs
# tried, and took 0.83, 0.91, 0.85 and 0.99x the seconds (the first 24 infeasible NLPs of the +Robots and
# +Actions held-out sets). Labelling keeps 30 (`LABEL_SOLVER`): its labels stay as made.
#
# Every conflict must also fail LM from its held blocks' other grasp faces (`restarts.grasp_turns`) before it is
# returned: Gaussian verification almost never turns a grasp by 90°, and some labelled conflicts were picks that
# another face solves beside an obstacle (see that function).
#
# A set that no reduction settles is solved keyframe by keyframe before it is called unsettled
# (`search.keyframe_search`): each prefix from the previous one's solution, the robots where they were, or the
# blocks held at the new keyframe turned to another grasp face. The same search runs once on the whole plan when
# a reduced conflict is first refuted (`SolverConfig.policy.search_on_refutation`), and every conflict must also fail it
# before its restarts (`SolverConfig.verify.search`): grown keyframe by keyframe, a conflict that restarts and
# grasp turns let through is solved (docs/verification.md). The search of a whole plan or an unsettled set backtracks
# (`search.backtracking_search`): an earlier keyframe's choice, a handover's grasp say, can make a later step
# impossible; the verification's search of a small conflict does not. A set of most of a plan that Alg. 1 would
# reduce as it is gets the cheapest of them first (`policy.probe`, `search.grown_search`: no redraws, no
# backtracking): it settles the plans LM alone calls infeasible there, and where it fails it costs the least
# (docs/verification.md, "Most of a plan goes to the search before it is reduced").
SOLVER = SolverConfig(
    lm=LMConfig(stall_window=5, stall_decrease=0.02, adaptive_lambda=True),
    restarts=RestartConfig(hops=1),
    verify=VerifyConfig(confirm_restarts=3, restarts=12, restarts_large=40, starts=grasp_turns, search=keyframe_search),
    policy=ExtractionPolicy(strict_attempts=0, search=backtracking_search, probe=grown_search),
)

# Labelling (`fnlp generate`) gives a plan up after one refuted screened reduction, not three
# (`screened_attempts=1`); extraction keeps three, as a user's one plan is worth the extra tries. Labelling
# 40 NLPs both ways with the attack on every conflict (bench/bench_label_speed.py --variants screened_3 default
# --n 10 --max-solves 100 --attack --seed 8000000, the variants then named default and screened_1): 1.06x
# (Train), 1.08x (+Blocks), 1.11x (+Robots), 1.14x (+Actions) less time, the very same conflicts, skips and
# fakes on 40 of 40 NLPs (and on 20 of 20 at --seed 6000000, 1.00-1.08x).
#
# Labelling's search does not backtrack (`search=keyframe_search`): on a plan that stays unsettled, backtracking
# re-solves every later prefix afresh and spends the labeller's solve budget (+Robots 9700005 runs into it, and
# +Robots takes 1.74x the seconds per NLP: `bench/bench_label_speed.py --variants default backtracking --settings
# robots --n 6 --seed 9700000 --max-solves 100`), while a user's one plan is worth the answer it may get.
LABEL_SOLVER = SOLVER.replace(
    policy={"screened_attempts": 1, "search": keyframe_search}, verify={"confirm_restarts": 30}
)


def build_nlp(scene: Scene, actions: list[Action], config: SolverConfig | None = None) -> FactoredNLP:
    """The Factored-NLP of `actions` in `scene`; raises `InvalidSequenceError` on a bad plan.

    Solved by default with `SOLVER`: restarts re-draw only the neighbourhood of the worst constraint.

    `SolverConfig(restarts=RestartConfig(sampler=manip_factors.restarts.restart_sampler))` takes every other restart
    from other IK branches and grasp faces (an option; see that module).
    """
    frames = simulate(scene, actions)
    T = len(actions)
    keys = Keys(tuple(r.name for r in scene.robots), tuple(o.name for o in scene.objects))
    robots = {r.name: Robot(r.pose3) for r in scene.robots}
    shapes = {o.name: box(o.size) for o in scene.objects}
    table_shapes = {t.name: box(t.size) for t in scene.tables}
    home = home_config(robots)
    w = _NLPWriter()
    values = gtsam.Values()
    variables: list[Variable] = []

    def var(key: int, kind: str, cls: VarClass, name: str, value, step: int, entity: str, data: dict) -> None:
        values.insert(key, value)
        z = features(cls, initial=value, **data)
        variables.append(Variable(key, kind, z, f"{name}@{step}", {"step": step, "entity": entity}))

    poses, starts = plan_start(scene, frames, robots)
    reaches, feature_cost = counted_reach_errors(scene, frames, poses, robots, starts, clear=True)
    moved: set[str] = set()  # objects that left their start pose at or before t
    for t in range(T + 1):
        parents = frames[t]
        action = actions[t - 1] if t > 0 else None
        if action is not None:
            moved.add(action.obj)
        # ---- variables of keyframe t
        for r in scene.robots:
            q0, miss = starts[t][r.name]
            data = {"pose": r.pose3, "start_error": miss, "reach_error": reaches[t][r.name]}
            var(keys.q(r.name, t), "robot_q", "robot", f"q[{r.name}]", q0, t, r.name, data)
        for o in scene.objects:
            X0, x0 = poses[t][o.name]
            var(keys.X(o.name, t), "object_abs", "abs", f"X[{o.name}]", X0, t, o.name, {"size": o.size})
            cls, data = _relative_class(scene, o.name, parents[o.name], t, frames)
            var(keys.x(o.name, t), "object_rel", cls, f"x[{o.name}]", x0, t, o.name, data)
        # ---- constraints of keyframe t
        for r in scene.robots:
            q = keys.q(r.name, t)
            if t == 0:
                w.add(F.ref_config_factor(q, home), "Ref", t, (r.name,), f"Ref(q[{r.name}])")
            w.add(F.joint_limit_term(q, robots[r.name]), "JointLimits", t, (r.name,), f"JointLimits({r.name})")
        for o in scene.objects:
            p = parents[o.name]
            X, x = keys.X(o.name, t), keys.x(o.name, t)
            w.add(*_pose_diff(scene, keys, robots, X, x, p, t), t, (o.name, p.name), f"PoseDiff({o.name}|{p.name})")
            if t == 0:
                w.add(F.ref_pose_factor(x, scene.start_relative(o.name)), "Ref", t, (o.name,), f"Ref(x[{o.name}])")
                continue
            old = frames[t - 1][o.name]
            if old == p:
                w.add(F.identity_factor(keys.x(o.name, t - 1), x), "Equal", t, (o.name,), f"Equal(x[{o.name}])")
                continue
            factor, kind = _pose_diff(scene, keys, robots, X, keys.x(o.name, t - 1), old, t)
            w.add(
                factor,
                KIN_OF[kind],
                t,
                (o.name, old.name, p.name),
                f"Kin({o.name}: {old.name}→{p.name})",
            )
            if p.kind == "gripper":
                w.add(
                    F.grasp_term(x, scene.object(o.name).size),
                    "Grasp",
                    t,
                    (o.name, p.name),
                    f"Grasp({p.name} on {o.name})",
                )
            else:
                support = scene.table(p.name).size if p.kind == "table" else scene.object(p.name).size
                w.add(
                    F.placement_term(x, support, scene.object(o.name).size),
                    "Pos",
                    t,
                    (o.name, p.name),
                    f"Pos({o.name} on {p.name})",
                )
        _collisions(w, scene, keys, robots, shapes, table_shapes, frames, moved, t)

    nlp = FactoredNLP(w.graph, values, variables, w.constraints, config=config or SOLVER, terms=w.terms)
    nlp.meta.update(
        {
            "domain": BUILDER_NAME,
            "feature_dim": FEATURE_DIM,
            "builder": {
                "name": BUILDER_NAME,
                "spec": {"scene": scene.to_dict(), "actions": [a.to_dict() for a in actions]},
            },
            "feature_cost": feature_cost,  # the reach column's small NLPs: what a method that reads z⁰ pays
        }
    )
    return nlp


def rebuild(spec: dict) -> FactoredNLP:
    """The `gtsam_fnlp.builders` entry point: rebuild an NLP from its saved scene and actions."""
    return build_nlp(Scene.from_dict(spec["scene"]), [Action.from_dict(a) for a in spec["actions"]])


def _relative_class(scene: Scene, obj: str, parent: Parent, t: int, frames: list) -> tuple[VarClass, dict]:
    """The semantic class of x[o]@t and the unary-constraint data its features carry."""
    o = scene.object(obj)
    if t == 0:
        return "rel_ref", {"pose": scene.start_pose(obj)}
    if frames[t - 1][obj] == parent:
        return "rel_equal", {}
    if parent.kind == "gripper":
        return "rel_grasp", {"size": o.size}
    if parent.kind == "table":
        table = scene.table(parent.name)
        return "rel_place", {"size": o.size, "support_size": table.size, "pose": table.pose3}
    return "rel_place", {"size": o.size, "support_size": scene.object(parent.name).size}


def _pose_diff(scene: Scene, keys: Keys, robots: dict[str, Robot], X: int, x: int, parent: Parent, t: int):
    """(factor, kind) for X = parent@t ∘ x."""
    if parent.kind == "table":
        return F.pose_diff_fixed_term(X, x, scene.table(parent.name).pose3), "PoseDiffTable"
    if parent.kind == "gripper":
        return F.pose_diff_gripper_term(X, keys.q(parent.name, t), x, robots[parent.name]), "PoseDiffGripper"
    return F.pose_diff_object_term(X, keys.X(parent.name, t), x), "PoseDiffObject"


def _beyond_reach(robot: Robot, pose: gtsam.Pose3, shape) -> bool:
    """A fixed body farther from the base than the arm's reach plus the margin (the factor's own early exit)."""
    gap = np.linalg.norm(robot.base.translation() - pose.translation()) - robot.arm.reach - bounding_radius(shape)
    return bool(gap >= COLLISION_MARGIN)


def _collisions(w, scene, keys, robots, shapes, table_shapes, frames, moved, t) -> None:
    """Collision hinges of keyframe t, leaving out pairs in contact by the plan.

    At t an object touches its parent, and at a switch also its previous parent: the table it
    is picked from, the gripper that hands it over or places it.
    """
    contacts = {o: {frames[t][o]} | ({frames[t - 1][o]} if t > 0 else set()) for o in frames[t]}
    objects = [o.name for o in scene.objects]
    names = list(robots)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            w.add(
                F.robot_robot_collision_term(keys.q(a, t), keys.q(b, t), robots[a], robots[b]),
                "CollisionRobotRobot",
                t,
                (a, b),
                f"Collision({a}, {b})",
            )
        for tab in scene.tables:
            if _beyond_reach(robots[a], tab.pose3, table_shapes[tab.name]):
                continue  # no configuration brings the arm near it: the hinge could never act
            w.add(
                F.robot_fixed_collision_term(keys.q(a, t), robots[a], table_shapes[tab.name], tab.pose3),
                "CollisionRobotTable",
                t,
                (a, tab.name),
                f"Collision({a}, {tab.name})",
            )
        for o in objects:
            if Parent("gripper", a) in contacts[o]:
                continue
            w.add(
                F.robot_box_collision_term(keys.q(a, t), keys.X(o, t), robots[a], shapes[o]),
                "CollisionRobotObject",
                t,
                (a, o),
                f"Collision({a}, {o})",
            )
    for i, a in enumerate(objects):
        for b in objects[i + 1 :]:
            if a not in moved and b not in moved:
                continue
            if Parent("object", b) in contacts[a] or Parent("object", a) in contacts[b]:
                continue
            w.add(
                F.box_box_collision_term(keys.X(a, t), keys.X(b, t), shapes[a], shapes[b]),
                "CollisionObjectObject",
                t,
                (a, b),
                f"Collision({a}, {b})",
            )
        if a not in moved:
            continue
        for tab in scene.tables:
            if Parent("table", tab.name) in contacts[a]:
                continue
            w.add(
                F.box_fixed_collision_term(keys.X(a, t), shapes[a], table_shapes[tab.name], tab.pose3),
                "CollisionObjectTable",
                t,
                (a, tab.name),
                f"Collision({a}, {tab.name})",
            )
