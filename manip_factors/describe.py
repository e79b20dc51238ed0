"""Conflicts of a manipulation NLP in a roboticist's words: which step, robot, object, constraints."""

from __future__ import annotations

from collections import defaultdict

from gtsam_fnlp import Conflict, FactoredNLP
from manip_factors.actions import Action
from manip_factors.kinds import BOOKKEEPING


def actions_of(nlp: FactoredNLP) -> list[Action]:
    """The action sequence an NLP was built from (from its builder metadata)."""
    spec = nlp.meta.get("builder", {}).get("spec", {})
    return [Action.from_dict(a) for a in spec.get("actions", [])]


def entity_label(nlp: FactoredNLP, name: str) -> str:
    """'robot r1', 'block b2', 'obstacle o1' (from the scene the NLP was built from)."""
    scene = nlp.meta.get("builder", {}).get("spec", {}).get("scene", {})
    if any(r["name"] == name for r in scene.get("robots", [])):
        return f"robot {name}"
    for o in scene.get("objects", []):
        if o["name"] == name:
            return f"{o['cls']} {name}"
    return name


def conflict_by_step(nlp: FactoredNLP, conflict: Conflict) -> dict[int, dict]:
    """Per keyframe: the entities whose variables are in the conflict and its constraints' names."""
    steps: dict[int, dict] = defaultdict(lambda: {"entities": [], "constraints": []})
    for k in nlp.keys:
        if k in conflict.variables:
            v = nlp.variables[k]
            ent = steps[v.meta["step"]]["entities"]
            if v.meta["entity"] not in ent:
                ent.append(v.meta["entity"])
    for i in sorted(conflict.constraints):
        c = nlp.constraints[i]
        if c.kind not in BOOKKEEPING or len(conflict.constraints) < 4:
            steps[c.meta["step"]]["constraints"].append(c.name.rsplit("@", 1)[0])
    return dict(sorted(steps.items()))


def describe_conflict(nlp: FactoredNLP, conflict: Conflict) -> str:
    """Multi-line text: one line per keyframe the conflict touches, with its action."""
    actions = actions_of(nlp)
    steps = conflict_by_step(nlp, conflict)
    lines = [
        f"minimal conflict: {len(conflict.variables)} variables, {len(conflict.constraints)} constraints, "
        f"keyframes {min(steps)}–{max(steps)}"
    ]
    for t, info in steps.items():
        what = f"step {t} ({actions[t - 1]})" if 0 < t <= len(actions) else f"step {t} (start)"
        cons = ", ".join(info["constraints"]) or "—"
        lines.append(f"  {what}: {', '.join(info['entities'])} — {cons}")
    return "\n".join(lines)


def headline(nlp: FactoredNLP, conflict: Conflict) -> str:
    """One sentence naming the latest step of the conflict, its robot, object and failing constraints."""
    actions = actions_of(nlp)
    steps = conflict_by_step(nlp, conflict)
    t = max(steps)
    info = steps[t]
    action = f" ({actions[t - 1]})" if 0 < t <= len(actions) else ""
    kinds = sorted({nlp.constraints[i].kind for i in conflict.constraints if nlp.constraints[i].meta["step"] == t})
    who = ", ".join(entity_label(nlp, e) for e in info["entities"])
    return f"step {t}{action}: {who} cannot satisfy {', '.join(kinds)} together"
