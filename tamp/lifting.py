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

Lifting rule. A relative pose x[o]@t of a conflict C is a *link* when C ties it to x[o]@t-1 by `Equal`
and nothing else of C reads it but that `Equal`, the next keyframe's `Equal`, or the next keyframe's `Kin`:
it only carries o's pose from one keyframe to the next. Every keyframe of C with a variable that is
not a link is an *event*: the literals of C's constraints there (but the `Equal`s into links). Each
run of links, and each `Equal` or `Kin` of C that reads a non-link x[o]@t-1, is a *chain* of object o
from the event of its first pose to the event that reads its last. A plan *contains* C when it has
distinct steps, one per event, such that each event's literals hold at its step, each chain's first
event comes before its last, and no step strictly between them moves the chain's object; an event
at keyframe 0 (C's `Ref` constraints exist nowhere else) must be at step 0. Events not linked by
chains may come in any order: what one robot does while another waits, or does first, is the same
conflict.

Why that is sound: the plan's NLP then holds, at each event's step, the very constraints of C at
that event (same kinds, same entities: the same functions of the same scene's geometry) on the
corresponding variables, and along each chain the object's relative pose is a run of identity
(`Equal`) constraints, since nothing moves it. Identifying each run's variables with each other
turns that subgraph into C with its links identified likewise: C itself, up to renaming, with extra
constraints at most. It is infeasible whenever C is. Only keyframe 0 is pinned, no event is asked
to share a step, and only identity runs are stretched or shrunk, so nothing is excluded on a guess.
Two things are taken as given: C is infeasible (the oracle's verdict, as for every conflict), and
the plan is in the same scene.

`matches` finds the placements in a whole plan; `Monitor` tracks the open partial placements as the
planner grows a plan step by step.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from gtsam_fnlp import Conflict, FactoredNLP
from gtsam_fnlp.errors import FnlpError
from manip_factors.actions import Action, simulate
from manip_factors.describe import actions_of
from manip_factors.kinds import KIN, POSE_DIFF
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
    """The literals one event of a conflict needs, and its (non-link) variables."""

    step: int  # the keyframe in the plan the conflict was found in
    literals: frozenset[Literal]
    variables: tuple[tuple[str, str], ...]  # (variable kind, entity) at this keyframe

    @property
    def initial(self) -> bool:
        return ("initial",) in self.literals


@dataclass(frozen=True)
class Chain:
    """Object `obj` keeps still from event `first` (exclusive) to event `last` (exclusive), which comes later."""

    obj: str
    first: int
    last: int


@dataclass(frozen=True)
class LiftedConflict:
    """A conflict as a symbolic constraint: its events and the chains that order them."""

    events: tuple[Event, ...]
    chains: tuple[Chain, ...]
    source: tuple[str, ...] = ()  # the refuted plan, as text
    text: str = ""  # the conflict in named terms
    meta: dict = field(default_factory=dict, compare=False, hash=False)

    def before(self, j: int) -> frozenset[int]:
        """The events that must come before event j."""
        return frozenset(c.first for c in self.chains if c.last == j)

    def describe(self) -> str:
        """One line per event and chain, in the plan's words."""
        lines = []
        for i, e in enumerate(self.events):
            where = "at the start" if e.initial else f"at a step (step {e.step} of the refuted plan)"
            facts = ", ".join(_literal_text(lit) for lit in sorted(e.literals) if lit != ("initial",))
            facts = facts or ("the start poses" if e.initial else "any action")
            lines.append(f"event {i + 1}, {where}: {facts}")
        for c in self.chains:
            lines.append(f"{c.obj} stays where it is from event {c.first + 1} until event {c.last + 1}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "events": [{"step": e.step, "literals": [list(lit) for lit in sorted(e.literals)]} for e in self.events],
            "chains": [{"object": c.obj, "from": c.first, "to": c.last} for c in self.chains],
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
    if kind in POSE_DIFF:
        return [("after", entities[0], entities[1])]
    if kind == "Equal":
        return [("still", entities[0])]
    if kind in KIN:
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
    keys = frozenset(conflict.variables if isinstance(conflict, Conflict) else conflict)
    cons = [nlp.constraints[i] for i in sorted(nlp.induced_constraints(keys))]
    where = {k: (nlp.variables[k].kind, nlp.variables[k].meta["entity"], nlp.variables[k].meta["step"]) for k in keys}
    key_of = {w: k for k, w in where.items()}
    readers: dict[int, list] = {k: [] for k in keys}
    for c in cons:
        for k in c.keys:
            readers[k].append(c)

    def is_link(k: int) -> bool:
        kind, _, t = where[k]
        if kind != "object_rel" or t == 0:
            return False
        uses = [(c.kind, c.meta["step"]) for c in readers[k]]
        return ("Equal", t) in uses and all(
            (use == "Equal" and s in (t, t + 1)) or (use in KIN and s == t + 1) for use, s in uses
        )

    links = {k for k in keys if is_link(k)}
    steps = sorted({where[k][2] for k in keys - links})
    index = {t: i for i, t in enumerate(steps)}
    events = []
    for t in steps:
        literals: set[Literal] = {("initial",)} if t == 0 else set()
        for c in cons:
            if c.meta["step"] == t and not (
                c.kind == "Equal" and key_of.get(("object_rel", c.meta["entities"][0], t)) in links
            ):
                literals.update(constraint_literals(c.kind, c.meta["entities"]))
        variables = tuple(sorted((where[k][0], where[k][1]) for k in keys - links if where[k][2] == t))
        events.append(Event(t, frozenset(literals), variables))
    chains = set()
    for c in cons:
        obj, t = c.meta["entities"][0], c.meta["step"]
        if not (c.kind == "Equal" or c.kind in KIN) or key_of.get(("object_rel", obj, t)) in links:
            continue  # not a reader of x[o]@t-1, or a link's own Equal
        k = key_of[("object_rel", obj, t - 1)]
        while k in links:
            k = key_of[("object_rel", obj, where[k][2] - 1)]
        chains.add(Chain(obj, index[where[k][2]], index[t]))
    source = tuple(str(a) for a in actions_of(nlp))
    return LiftedConflict(tuple(events), tuple(sorted(chains, key=lambda c: (c.first, c.last, c.obj))), source, text)


def prefix_nogood(
    scene: Scene, actions: Sequence[Action], why: str = "no smaller conflict could be lifted"
) -> LiftedConflict:
    """The constraint that excludes every plan starting with `actions` (an infeasible plan's NLP is its prefix's).

    What the loop falls back on when a refuted plan yields no liftable conflict: each step is an event
    naming its action, chained to the previous one by every object, so no step fits between them.
    """
    movable = sorted(o.name for o in scene.objects)
    events = [Event(0, frozenset({("initial",)}), ())]
    events += [Event(t, frozenset({("does", str(a))}), ()) for t, a in enumerate(actions, 1)]
    chains = tuple(Chain(o, t - 1, t) for t in range(1, len(actions) + 1) for o in movable)
    return LiftedConflict(tuple(events), chains, tuple(map(str, actions)), f"the whole plan, excluded as it is: {why}")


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


def advance(c: LiftedConflict, matched: frozenset[int], v: View) -> list[tuple[frozenset[int], int | None]]:
    """The partial placements a step leads to from the events `matched` so far: (events, the one placed here).

    The step either places one more event whose chain predecessors are all placed, moving no object
    of an open chain that does not end there, or places none and moves no object of an open chain.
    """
    open_ = [ch for ch in c.chains if ch.first in matched and ch.last not in matched]
    out: list[tuple[frozenset[int], int | None]] = []
    if matched and all(ch.obj != v.obj for ch in open_):
        out.append((matched, None))
    for j, e in enumerate(c.events):
        if j in matched or e.initial or not c.before(j) <= matched:
            continue
        if all(ch.obj != v.obj for ch in open_ if ch.last != j) and event_holds(e, v):
            out.append((matched | {j}, j))
    return out


def _start(c: LiftedConflict, v: View) -> frozenset[int] | None:
    """The events placed at keyframe 0: its initial event if it holds there, none when there is none; None: never."""
    first = next((i for i, e in enumerate(c.events) if e.initial), None)
    if first is None:
        return frozenset()
    return frozenset({first}) if event_holds(c.events[first], v) else None


def matches(
    lifted: LiftedConflict, scene: Scene, actions: Sequence[Action], limit: int = 1000
) -> list[tuple[int, ...]]:
    """Placements (a step per event) of the lifted conflict in a plan; empty when the plan does not contain it."""
    steps = views(scene, actions)
    first = _start(lifted, steps[0])
    if first is None:
        return []
    branches: list[dict[int, int]] = [dict.fromkeys(first, 0)]
    for v in steps[1:]:
        grown = []
        for placed in branches[:limit]:
            for _events, j in advance(lifted, frozenset(placed), v):
                grown.append(placed if j is None else {**placed, j: v.t})
        if not first:  # no event at keyframe 0: a placement may begin at any later step (advance keeps no empty one)
            grown.append({})
        branches = grown
    k = len(lifted.events)
    done = {tuple(p[i] for i in range(k)) for p in branches if len(p) == k}
    return sorted(done)


def image(lifted: LiftedConflict, placement: Sequence[int]) -> list[tuple[str, str, int]]:
    """The variables (kind, entity, keyframe) of the conflict's copy at a placement, its chains' poses included."""
    out = [(kind, entity, tau) for e, tau in zip(lifted.events, placement) for kind, entity in e.variables]
    for ch in lifted.chains:
        out += [("object_rel", ch.obj, s) for s in range(placement[ch.first] + 1, placement[ch.last])]
    return sorted(set(out))


class Monitor:
    """The lifted conflicts as automata the planner runs along a plan: the open partial placements.

    A state is a frozenset of (conflict index, events placed); a conflict with no event at keyframe 0
    also has its empty placement, implicitly, at every step. A step that places a conflict's last
    event is refused.
    """

    def __init__(self, conflicts: Sequence[LiftedConflict]) -> None:
        self.conflicts = list(conflicts)
        self.anywhere = [n for n, c in enumerate(self.conflicts) if not any(e.initial for e in c.events)]
        self.watched = frozenset(  # objects whose "has moved" matters to some literal
            arg
            for c in self.conflicts
            for e in c.events
            for lit in e.literals
            if lit[0] in ("moved", "moved_any")
            for arg in lit[1:]
        )

    def start(self, v: View) -> frozenset[tuple[int, frozenset[int]]] | None:
        """The open placements at keyframe 0; None when a conflict lies wholly there (no plan avoids it)."""
        out = set()
        for n, c in enumerate(self.conflicts):
            placed = _start(c, v)
            if placed:
                if len(placed) == len(c.events):
                    return None
                out.add((n, placed))
        return frozenset(out)

    def step(
        self, state: frozenset[tuple[int, frozenset[int]]], v: View
    ) -> frozenset[tuple[int, frozenset[int]]] | None:
        """The open placements after a step; None when the step completes a conflict."""
        out = set()
        for n, placed in [*state, *((n, frozenset()) for n in self.anywhere)]:
            c = self.conflicts[n]
            for events, _ in advance(c, placed, v):
                if len(events) == len(c.events):
                    return None
                out.add((n, events))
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
