"""The symbolic manipulation world in PDDL: robots, blocks, obstacles, tables; pick, place, handover.

The domain is STRIPS with types (what pyperplan plans with). A problem is written per scene and
goal; its grounded operators map one to one onto `manip_factors.actions.Action`, so a symbolic
plan is an action sequence that `manip_factors.builder.build_nlp` builds as it is.

Facts: ``(on ?b ?s)`` a block rests on a table or a block, ``(holding ?r ?b)``, ``(handempty ?r)``,
``(clear ?s)`` nothing rests on a support (tables stay clear: anything fits beside), ``(resting ?b)``
a block is on a support (not held), ``(fixed ?o ?t)`` an obstacle stands on a table (it never moves:
the gripper cannot take it).
"""

from __future__ import annotations

from dataclasses import dataclass

from pyperplan.grounding import ground
from pyperplan.pddl.parser import Parser
from pyperplan.task import Operator, Task

from gtsam_fnlp.errors import FnlpError
from manip_factors.actions import Action
from manip_factors.scene import Scene

DOMAIN = """(define (domain manipulation)
  (:requirements :strips :typing)
  (:types robot support obstacle - object
          table block - support)
  (:predicates (on ?b - block ?s - support) (holding ?r - robot ?b - block) (handempty ?r - robot)
               (clear ?s - support) (resting ?b - block) (fixed ?o - obstacle ?t - table))
  (:action pick
    :parameters (?r - robot ?b - block ?s - support)
    :precondition (and (handempty ?r) (on ?b ?s) (clear ?b))
    :effect (and (holding ?r ?b) (clear ?s) (not (handempty ?r)) (not (on ?b ?s)) (not (resting ?b))))
  (:action place-table
    :parameters (?r - robot ?b - block ?t - table)
    :precondition (and (holding ?r ?b))
    :effect (and (on ?b ?t) (resting ?b) (handempty ?r) (not (holding ?r ?b))))
  (:action place-block
    :parameters (?r - robot ?b - block ?c - block)
    :precondition (and (holding ?r ?b) (clear ?c) (resting ?c))
    :effect (and (on ?b ?c) (resting ?b) (handempty ?r) (not (holding ?r ?b)) (not (clear ?c))))
  (:action handover
    :parameters (?g - robot ?r - robot ?b - block)
    :precondition (and (holding ?g ?b) (handempty ?r))
    :effect (and (holding ?r ?b) (handempty ?g) (not (holding ?g ?b)) (not (handempty ?r)))))
"""


class GoalError(FnlpError):
    """A goal names something the scene lacks, or asks what no plan can do."""


@dataclass(frozen=True)
class Goal:
    """A conjunction of ``on BLOCK SUPPORT`` facts."""

    on: tuple[tuple[str, str], ...]

    def __str__(self) -> str:
        return ", ".join(f"on {b} {s}" for b, s in self.on)

    def facts(self) -> list[str]:
        """The goal's ground PDDL facts, as pyperplan names them."""
        return [f"(on {b} {s})" for b, s in self.on]


def parse_goal(text: str, scene: Scene | None = None) -> Goal:
    """``"on b1 b2, on b2 b3"`` -> Goal; checked against the scene's names when one is given."""
    on = []
    for part in (p.strip() for p in text.replace(";", ",").split(",")):
        if not part:
            continue
        words = part.split()
        if len(words) != 3 or words[0] != "on":
            raise GoalError(f"goal part {part!r} is not 'on BLOCK SUPPORT'")
        on.append((words[1], words[2]))
    if not on:
        raise GoalError(f"empty goal {text!r}")
    goal = Goal(tuple(on))
    if scene is not None:
        check_goal(scene, goal)
    return goal


def check_goal(scene: Scene, goal: Goal) -> None:
    """Raise GoalError when a goal fact names an unknown block or support, or two facts contradict."""
    blocks = {b.name for b in scene.blocks}
    supports = blocks | {t.name for t in scene.tables}
    seen: dict[str, str] = {}
    for b, s in goal.on:
        if b not in blocks:
            raise GoalError(f"{b!r} is not a block of the scene (blocks: {', '.join(sorted(blocks))})")
        if s not in supports or s == b:
            raise GoalError(f"{s!r} is not a table or another block of the scene")
        if seen.get(b, s) != s:
            raise GoalError(f"the goal puts {b} on both {seen[b]} and {s}")
        seen[b] = s
    under = [s for _, s in goal.on if s in blocks]
    if len(under) != len(set(under)):
        raise GoalError("the goal puts two blocks on the same block")


def check_names(scene: Scene) -> None:
    """Raise when two entities share a name: plans and conflicts refer to them by name alone."""
    names = [t.name for t in scene.tables] + [o.name for o in scene.objects] + [r.name for r in scene.robots]
    doubles = sorted({n for n in names if names.count(n) > 1})
    if doubles:
        raise FnlpError(f"the scene names several entities {', '.join(doubles)}")


def problem_pddl(scene: Scene, goal: Goal) -> str:
    """The PDDL problem of reaching `goal` from the scene's start (every movable object on its table)."""
    check_names(scene)
    check_goal(scene, goal)
    objects = (
        [f"{r.name} - robot" for r in scene.robots]
        + [f"{t.name} - table" for t in scene.tables]
        + [f"{b.name} - block" for b in scene.blocks]
        + [f"{o.name} - obstacle" for o in scene.objects if o.cls != "block"]
    )
    init = [f"(handempty {r.name})" for r in scene.robots] + [f"(clear {t.name})" for t in scene.tables]
    for o in scene.objects:
        init += (
            [f"(on {o.name} {o.table})", f"(clear {o.name})", f"(resting {o.name})"]
            if o.cls == "block"
            else [f"(fixed {o.name} {o.table})"]
        )
    goal_text = " ".join(goal.facts())
    return (
        f"(define (problem scene-goal) (:domain manipulation)\n  (:objects {' '.join(objects)})\n"
        f"  (:init {' '.join(init)})\n  (:goal (and {goal_text})))\n"
    )


def ground_task(scene: Scene, goal: Goal) -> Task:
    """The grounded STRIPS task of the scene and goal (pyperplan's parser and grounding).

    Every operator is kept (no relevance pruning): an action the goal does not need can still
    be what steers a plan clear of a conflict. Operators are sorted by name, so that search
    order, and with it the plans found, does not depend on Python's hashing.
    """
    parser = Parser(None)
    parser.domInput = DOMAIN
    domain = parser.parse_domain(read_from_file=False)
    parser.probInput = problem_pddl(scene, goal)
    problem = parser.parse_problem(domain, read_from_file=False)
    task = ground(problem, remove_statics_from_initial_state=True, remove_irrelevant_operators=False)
    task.operators = sorted(task.operators, key=lambda op: op.name)
    return task


def to_action(op: Operator | str) -> Action:
    """A grounded operator, ``(pick r1 b1 t1)``, as the Action the builder takes."""
    name = op if isinstance(op, str) else op.name
    verb, *args = name.strip("()").split()
    if verb == "pick":
        return Action("pick", args[0], args[1])
    if verb in ("place-table", "place-block"):
        return Action("place", args[0], args[1], support=args[2])
    if verb == "handover":
        return Action("handover", args[1], args[2], giver=args[0])
    raise FnlpError(f"unknown operator {name!r}")
