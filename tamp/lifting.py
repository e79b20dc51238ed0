"""A minimal conflict lifted to a symbolic constraint: which plans contain the same infeasible subgraph.

Every constraint of a manipulation Factored-NLP (`manip_factors.builder`) is at one keyframe t and
reads that keyframe's variables, except `Equal` and `Kin`, which also read the previous keyframe's
relative pose x[o]@t-1. Whether a constraint is in a plan's NLP, and which one it is, depends only
on symbolic facts of its keyframe, which this module names *literals*:

====================  ============================================  =====================================
constraint            is in the NLP at keyframe t when              literals
====================  ============================================  =====================================
Ref                   t = 0                                         initial
JointLimits,          always (the robot-table pairs that the        (none)
Collision(r, r'),     builder leaves out are fixed by the scene)
Collision(r, table)
PoseDiff(o|p)         o's parent after step t is p                  after(o, p)
Equal(x[o])           o is not moved at step t                      still(o)
Kin(o: p→p')          o goes from parent p to p' at step t          before(o, p), after(o, p')
Grasp(r on o), Pos    o moves at step t, onto r / onto p            moves(o), after(o, r or p)
Collision(r, o)       r's gripper is o's parent neither before      apart(o, r)
                      nor after step t
Collision(o, o')      o or o' has moved by step t, neither rests    moved_any(o, o'), apart(o, o'),
                      on the other before or after step t           apart(o', o)
Collision(o, table)   o has moved by step t, and rests on the       moved(o), apart(o, table)
                      table neither before nor after it
====================  ============================================  =====================================

Lifting rule. A conflict C's keyframes are split into *anchored* ones and *chain* ones: a chain
keyframe holds only relative poses x[o]@t tied to x[o]@t-1 by C's `Equal` constraints, and no other
constraint of C. Each anchored keyframe becomes an *event*: the literals of C's constraints at that
keyframe. Between two consecutive events, the objects whose relative pose C carries across (C's
`Equal` and `Kin` constraints after the first event, up to the second) are the gap's *still* objects.
A plan *contains* C when it has steps τ1 < τ2 < … < τk such that event i's literals hold at step τi
(event 1 at τ1 = 0 when C touches keyframe 0, which only keyframe 0 can match: its `Ref` constraints
exist nowhere else) and no step strictly between τi and τi+1 moves a still object of gap i.

Why that is sound: the plan's NLP then holds, at the steps τi, the very constraints of C (same kinds,
same entities, so the same functions of the same scene's geometry) on the corresponding variables,
and between τi and τi+1 each still object's relative pose is a chain of identity (`Equal`)
constraints. Substituting the chain's ends for each other turns that subgraph into C itself, with
extra constraints at most: it is infeasible whenever C is. Keyframe 0 is never shifted, a
non-anchored keyframe of the plan is never asked for more than its identity chains, and the gaps
never shrink below one step, so nothing is excluded on a guess. Two things are taken as given:
C is infeasible (the oracle's verdict, as for every conflict), and the plan is in the same scene.

`matches` checks a whole plan; `Monitor` checks a plan as the planner grows it, step by step.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from gtsam_fnlp import Conflict, FactoredNLP
from gtsam_fnlp.errors import FnlpError
from manip_factors.actions import Action, simulate
from manip_factors.describe import actions_of
from manip_factors.scene import Scene

Literal = tuple[str, ...]


class LiftError(FnlpError):
    """A conflict holds a constraint kind whose presence this module cannot tell from symbolic facts."""


@dataclass(frozen=True)
class View:
    """One step of a plan, as the literals see it: parents before and after, the moved object, what moved so far."""

    t: int
    before: Mapping[str, str]
    after: Mapping[str, str]
    obj: str | None  # the action's object (None at keyframe 0)
    moved: frozenset[str]  # objects moved at this step or before
    action: str = ""


@dataclass(frozen=True)
class Event:
    """The literals one anchored keyframe of a conflict needs, and that keyframe's variables."""

    step: int  # the keyframe in the plan the conflict was found in
    literals: frozenset[Literal]
    variables: tuple[tuple[str, str], ...]  # (variable kind, entity) at this keyframe

    @property
    def initial(self) -> bool:
        return ("initial",) in self.literals


@dataclass(frozen=True)
class LiftedConflict:
    """A conflict as a symbolic constraint: events in order, and per gap the objects that must keep still."""

    events: tuple[Event, ...]
    still: tuple[frozenset[str], ...]  # len(events) - 1
    source: tuple[str, ...] = ()  # the refuted plan, as text
    text: str = ""  # the conflict in named terms
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    def describe(self) -> str:
        """One line per event and gap, in the plan's words."""
        lines = []
        for i, e in enumerate(self.events):
            where = "at the start" if e.initial else f"at some step (step {e.step} of the refuted plan)"
            facts = ", ".join(_literal_text(lit) for lit in sorted(e.literals) if lit != ("initial",)) or "—"
            lines.append(f"{where}: {facts}")
            if i < len(self.still):
                objs = ", ".join(sorted(self.still[i])) or "nothing"
                lines.append(f"  then any steps that leave {objs} where they are")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "events": [{"step": e.step, "literals": [list(lit) for lit in sorted(e.literals)]} for e in self.events],
            "still": [sorted(s) for s in self.still],
            "refuted_plan": list(self.source),
            "rule": self.describe(),
        }


def _literal_text(lit: Literal) -> str:
    name, *args = lit
    return {
        "after": lambda o, p: f"{o} ends on {p}",
        "before": lambda o, p: f"{o} starts on {p}",
        "still": lambda o: f"{o} stays",
        "moves": lambda o: f"{o} moves",
        "apart": lambda o, p: f"{o} not on {p}",
        "moved": lambda o: f"{o} has moved",
        "moved_any": lambda a, b: f"{a} or {b} has moved",
        "does": lambda a: a,
    }[name](*args)


def constraint_literals(kind: str, entities: Sequence[str]) -> list[Literal]:
    """The symbolic facts under which the builder puts this constraint into a plan's NLP (module table)."""
    if kind == "Ref":
        return [("initial",)]
    if kind in ("JointLimits", "CollisionRobotRobot", "CollisionRobotTable"):
        return []
    if kind.startswith("PoseDiff"):
        return [("after", entities[0], entities[1])]
    if kind == "Equal":
        return [("still", entities[0])]
    if kind.startswith("Kin"):
        return [("before", entities[0], entities[1]), ("after", entities[0], entities[2])]
    if kind in ("Grasp", "Pos"):
        return [("moves", entities[0]), ("after", entities[0], entities[1])]
    if kind == "CollisionRobotObject":
        robot, obj = entities
        return [("apart", obj, robot)]
    if kind == "CollisionObjectObject":
        a, b = entities
        return [("moved_any", *sorted((a, b))), ("apart", a, b), ("apart", b, a)]
    if kind == "CollisionObjectTable":
        obj, table = entities
        return [("moved", obj), ("apart", obj, table)]
    raise LiftError(f"no lifting rule for constraint kind {kind!r}")


def holds(lit: Literal, v: View) -> bool:
    """Whether one literal holds at a step."""
    name = lit[0]
    if name == "initial":
        return v.t == 0
    if name == "after":
        return v.after[lit[1]] == lit[2]
    if name == "before":
        return v.before[lit[1]] == lit[2]
    if name == "still":
        return v.obj != lit[1]
    if name == "moves":
        return v.obj == lit[1]
    if name == "apart":
        return v.before[lit[1]] != lit[2] and v.after[lit[1]] != lit[2]
    if name == "moved":
        return lit[1] in v.moved
    if name == "moved_any":
        return lit[1] in v.moved or lit[2] in v.moved
    if name == "does":
        return v.action == lit[1]
    raise LiftError(f"unknown literal {lit!r}")


def event_holds(e: Event, v: View) -> bool:
    """Whether an event's literals all hold at a step (a non-initial event never matches keyframe 0)."""
    if (v.t == 0) != e.initial:
        return False
    return all(holds(lit, v) for lit in e.literals)


def lift(nlp: FactoredNLP, conflict: Conflict | Iterable[int], text: str = "") -> LiftedConflict:
    """The lifted constraint of a conflict of a manipulation NLP (module docstring: the rule)."""
    keys = conflict.variables if isinstance(conflict, Conflict) else frozenset(conflict)
    cons = conflict.constraints if isinstance(conflict, Conflict) else frozenset(nlp.induced_constraints(keys))
    variables: dict[int, list[tuple[str, str]]] = {}
    for k in keys:
        v = nlp.variables[k]
        variables.setdefault(v.meta["step"], []).append((v.kind, v.meta["entity"]))
    at: dict[int, list] = {t: [] for t in variables}
    for i in cons:
        c = nlp.constraints[i]
        at.setdefault(c.meta["step"], []).append(c)
    anchored = [t for t in sorted(variables) if not _chain_step(t, variables, at)]
    events, still = [], []
    for n, t in enumerate(anchored):
        literals: set[Literal] = {("initial",)} if t == 0 else set()
        for c in at.get(t, ()):
            literals.update(constraint_literals(c.kind, c.meta["entities"]))
        events.append(Event(t, frozenset(literals), tuple(sorted(variables[t]))))
        if n:
            carried = {c.meta["entities"][0] for s in range(anchored[n - 1] + 1, t + 1) for c in at.get(s, ())
                       if c.kind == "Equal" or c.kind.startswith("Kin")}
            still.append(frozenset(carried))
    source = tuple(str(a) for a in actions_of(nlp))
    return LiftedConflict(tuple(events), tuple(still), source, text)


def _chain_step(t: int, variables: Mapping[int, list], at: Mapping[int, list]) -> bool:
    """A keyframe of the conflict that holds only relative poses tied to the previous keyframe's by Equal."""
    if t == 0 or t - 1 not in variables:
        return False
    cons = at.get(t, [])
    tied = {c.meta["entities"][0] for c in cons if c.kind == "Equal"}
    return all(c.kind == "Equal" for c in cons) and all(
        kind == "object_rel" and entity in tied for kind, entity in variables[t]
    )


def prefix_nogood(scene: Scene, actions: Sequence[Action]) -> LiftedConflict:
    """The constraint that excludes every plan starting with `actions` (an infeasible plan's NLP is its prefix's).

    What the loop falls back on when a refuted plan yields no liftable conflict: every step is an
    event naming its action, and a gap may hold no step (every action moves some object).
    """
    movable = frozenset(o.name for o in scene.objects)
    events = [Event(0, frozenset({("initial",)}), ())]
    events += [Event(t, frozenset({("does", str(a))}), ()) for t, a in enumerate(actions, 1)]
    return LiftedConflict(tuple(events), tuple(movable for _ in actions), tuple(map(str, actions)),
                          "the whole plan (no smaller conflict could be lifted)")


def views(scene: Scene, actions: Sequence[Action]) -> list[View]:
    """The plan's steps 0..T as `View`s."""
    frames = simulate(scene, list(actions))
    parents = [{o: p.name for o, p in f.items()} for f in frames]
    out = [View(0, parents[0], parents[0], None, frozenset())]
    moved: set[str] = set()
    for t, a in enumerate(actions, 1):
        moved.add(a.obj)
        out.append(View(t, parents[t - 1], parents[t], a.obj, frozenset(moved), str(a)))
    return out


def matches(lifted: LiftedConflict, scene: Scene, actions: Sequence[Action]) -> list[tuple[int, ...]]:
    """Every placement (τ1, …, τk) of the lifted conflict in a plan; empty when the plan does not contain it."""
    steps = views(scene, actions)
    found: list[tuple[int, ...]] = []

    def extend(placed: tuple[int, ...]) -> None:
        i = len(placed)
        if i == len(lifted.events):
            found.append(placed)
            return
        first = 0 if i == 0 else placed[-1] + 1
        for tau in range(first, len(steps)):
            if event_holds(lifted.events[i], steps[tau]):
                extend((*placed, tau))
            if i > 0 and steps[tau].obj in lifted.still[i - 1]:
                return  # a still object moved: no later step can be event i
            if i == 0 and lifted.events[0].initial:
                return

    extend(())
    return found


def image(lifted: LiftedConflict, placement: Sequence[int]) -> list[tuple[str, str, int]]:
    """The variables (kind, entity, keyframe) of the conflict's copy at a placement, identity chains included."""
    out = [(kind, entity, tau) for e, tau in zip(lifted.events, placement) for kind, entity in e.variables]
    for i, objs in enumerate(lifted.still):
        out += [("object_rel", o, s) for o in sorted(objs) for s in range(placement[i] + 1, placement[i + 1])]
    return out


class Monitor:
    """The lifted conflicts as automata the planner runs along a plan: which partial matches are open.

    A state is a frozenset of (conflict index, events matched) with the conflict waiting in the gap
    after its last matched event; a step that completes any conflict is refused.
    """

    def __init__(self, conflicts: Sequence[LiftedConflict]) -> None:
        self.conflicts = list(conflicts)
        self.watched = frozenset(  # objects whose "has moved" matters to some literal
            arg for c in self.conflicts for e in c.events for lit in e.literals
            if lit[0] in ("moved", "moved_any") for arg in lit[1:]
        )

    def start(self, v: View) -> frozenset[tuple[int, int]] | None:
        """The open matches at keyframe 0; None when a conflict lies wholly there (no plan avoids it)."""
        open_: set[tuple[int, int]] = set()
        for n, c in enumerate(self.conflicts):
            if c.events[0].initial and event_holds(c.events[0], v):
                if len(c.events) == 1:
                    return None
                open_.add((n, 1))
        return frozenset(open_)

    def step(self, state: frozenset[tuple[int, int]], v: View) -> frozenset[tuple[int, int]] | None:
        """The open matches after a step; None when the step completes a conflict."""
        out: set[tuple[int, int]] = set()
        for n, c in enumerate(self.conflicts):
            if not c.events[0].initial:
                if event_holds(c.events[0], v):
                    if len(c.events) == 1:
                        return None
                    out.add((n, 1))
        for n, i in state:
            c = self.conflicts[n]
            if event_holds(c.events[i], v):
                if i + 1 == len(c.events):
                    return None
                out.add((n, i + 1))
            if v.obj not in c.still[i - 1]:
                out.add((n, i))
        return frozenset(out)

    def contains(self, scene: Scene, actions: Sequence[Action]) -> bool:
        """Whether a plan contains any of the conflicts (the automata run along the whole plan)."""
        steps = views(scene, actions)
        state = self.start(steps[0])
        for v in steps[1:]:
            if state is None:
                return True
            state = self.step(state, v)
        return state is None

