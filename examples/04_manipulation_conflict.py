"""Why a manipulation plan fails, in the plan's own words (needs the manip extra).

The demo scene: two Pandas face each other; r1 stacks b1 on b2, r2 picks b3 and places it on
table t3, which stands beyond r2's reach. `build_nlp` turns scene and plan into the keyframe
Factored-NLP (robot configurations, object poses; kinematics, grasp, placement, collision and
joint-limit constraints), QuickXplain finds its minimal conflict, and `describe_conflict` says it
per step of the plan.

    .venv/bin/python examples/04_manipulation_conflict.py
"""

from __future__ import annotations

from gtsam_fnlp import find_conflicts
from manip_factors.builder import build_nlp
from manip_factors.demo import demo_scene
from manip_factors.describe import describe_conflict, headline


def main() -> None:
    """Build the demo plan's NLP, find its conflict and print it."""
    scene, plan = demo_scene()
    nlp = build_nlp(scene, plan)
    print(f"{len(nlp.variables)} variables, {len(nlp.constraints)} constraints")
    (conflict,) = find_conflicts(nlp, method="quickxplain")
    print(headline(nlp, conflict))
    print(describe_conflict(nlp, conflict))
    print(f"{len(conflict.variables)} variables, {conflict.stats.solves} solves, {conflict.stats.seconds:.2f} s")


if __name__ == "__main__":
    main()
