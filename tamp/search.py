"""The symbolic planner: pyperplan's A* on the grounded PDDL task, with the lifted conflicts as monitors.

Each search returns a shortest plan (A* with an admissible heuristic) among those that contain none
of the lifted conflicts: the conflicts' automata (`tamp.lifting.Monitor`) run inside the search
state, and a step that would complete a conflict is not a successor. A refuted plan contains its
own conflict, so the next search returns another plan, as short or longer. The search is bounded
by a plan length and a deadline; with no plan left it says whether the length bound cut anything.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

from pyperplan.search.a_star import astar_search
from pyperplan.task import Task

from manip_factors.actions import Action
from manip_factors.scene import Scene
from tamp.lifting import LiftedConflict, Monitor, View
from tamp.pddl import Goal, ground_task, to_action


class SearchTimeout(Exception):
    """The symbolic search ran past its deadline."""


@dataclass
class SearchResult:
    """A plan, or why there is none: "exhausted" (no plan of any length), "length" (none within the bound), "time"."""

    actions: list[Action] | None
    status: str  # "plan", "exhausted", "length", "time", "start"
    expanded: int
    seconds: float


class MonitoredTask(Task):
    """The grounded task whose states also carry the conflicts' open matches and the watched objects' "moved"."""

    def __init__(self, task: Task, scene: Scene, conflicts: Sequence[LiftedConflict], deadline: float | None) -> None:
        super().__init__(task.name, task.facts, task.initial_state, task.goals, task.operators)
        self.monitor = Monitor(conflicts)
        self.deadline = deadline
        self.expanded = 0
        self.fixed = {o.name: o.table for o in scene.objects if o.cls != "block"}
        self.robots = frozenset(r.name for r in scene.robots)
        self.blocks = frozenset(b.name for b in scene.blocks)
        self.actions = {op.name: to_action(op) for op in task.operators}
        self.initial_state = self._initial(task.initial_state)

    def _initial(self, state: frozenset[str]) -> frozenset[str] | None:
        parents = self.parents(state)
        open_ = self.monitor.start(View(0, parents, parents, None, frozenset()))
        return None if open_ is None else state | _monitor_facts(open_, ())

    def parents(self, state: frozenset[str]) -> dict[str, str]:
        """Each object's parent (a support's or a robot's name) in a state."""
        out = dict(self.fixed)
        for fact in state:
            if fact.startswith("(on "):
                b, s = fact[4:-1].split()
                out[b] = s
            elif fact.startswith("(holding "):
                r, b = fact[9:-1].split()
                out[b] = r
        return out

    def get_successor_states(self, state: frozenset[str]) -> list:
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise SearchTimeout
        self.expanded += 1
        parents = self.parents(state)
        open_, moved, facts = _read_monitor(state)
        out = []
        for op in self.operators:
            if not op.preconditions <= facts:
                continue
            a = self.actions[op.name]
            after = dict(parents)
            after[a.obj] = a.robot if a.verb in ("pick", "handover") else a.support
            now_moved = moved | {a.obj}
            step = self.monitor.step(open_, View(1, parents, after, a.obj, now_moved, str(a)))
            if step is None:
                continue  # the step would complete a known conflict
            watched = now_moved & self.monitor.watched
            out.append((op, op.apply(facts) | _monitor_facts(step, watched)))
        return out


def _monitor_facts(open_: frozenset[tuple[int, frozenset[int]]], moved) -> frozenset[str]:
    """The open placements and the watched moved objects as facts of the search state."""
    placed = [f"(open {n} {'-'.join(map(str, sorted(events)))})" for n, events in open_]
    return frozenset(placed + [f"(moved {o})" for o in moved])


def _read_monitor(
    state: frozenset[str],
) -> tuple[frozenset[tuple[int, frozenset[int]]], frozenset[str], frozenset[str]]:
    """The open matches, the watched objects moved so far, and the task's own facts of a state."""
    open_, moved, facts = [], [], []
    for fact in state:
        if fact.startswith("(open "):
            n, events = fact[6:-1].split()
            open_.append((int(n), frozenset(map(int, events.split("-")))))
        elif fact.startswith("(moved "):
            moved.append(fact[7:-1])
        else:
            facts.append(fact)
    return frozenset(open_), frozenset(moved), frozenset(facts)


class GoalDistance:
    """An admissible estimate of the steps left: every action moves one block, so count, per block, the
    actions it still needs at least (a goal block elsewhere: pick and place, or place when held; a block
    on top of a goal block or goal support that has to change: one pick)."""

    def __init__(self, task: MonitoredTask, goal: Goal, max_length: int) -> None:
        self.task, self.goal, self.max_length = task, goal, max_length
        self.cut = False  # the length bound pruned some node

    def __call__(self, node) -> float:
        parents = self.task.parents(node.state)
        on_top = {s: b for b, s in parents.items()}
        need: dict[str, int] = {}
        for b, s in self.goal.on:
            if parents.get(b) == s:
                continue
            need[b] = 1 if parents.get(b) in self.task.robots else 2
            for blocked in (s, b) if s in self.task.blocks else (b,):
                top = on_top.get(blocked)
                if top is not None and top != b:
                    need.setdefault(top, 1)
        h = sum(need.values())
        if node.g + h > self.max_length:
            self.cut = True
            return float("inf")
        return h


class Planner:
    """Shortest plans of one scene and goal that avoid the conflicts given."""

    def __init__(self, scene: Scene, goal: Goal) -> None:
        self.scene, self.goal = scene, goal
        self.task = ground_task(scene, goal)

    def plan(
        self, conflicts: Sequence[LiftedConflict], max_length: int = 12, deadline: float | None = None
    ) -> SearchResult:
        """A shortest plan of at most `max_length` actions that contains none of `conflicts`."""
        start = time.perf_counter()
        task = MonitoredTask(self.task, self.scene, conflicts, deadline)
        if task.initial_state is None:
            return SearchResult(None, "start", 0, time.perf_counter() - start)
        h = GoalDistance(task, self.goal, max_length)
        try:
            ops = astar_search(task, h)
        except SearchTimeout:
            return SearchResult(None, "time", task.expanded, time.perf_counter() - start)
        seconds = time.perf_counter() - start
        if ops is None:
            return SearchResult(None, "length" if h.cut else "exhausted", task.expanded, seconds)
        return SearchResult([to_action(op) for op in ops], "plan", task.expanded, seconds)
