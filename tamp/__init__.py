"""Conflict-based task and motion planning on top of the manipulation Factored-NLP (paper §VI-E).

A symbolic planner (pyperplan, on PDDL written from the scene and the goal) proposes the shortest
plan; `manip_factors.builder.build_nlp` builds its Factored-NLP; an infeasible plan's minimal
conflict, found by any `find_conflicts` method, is lifted to a symbolic constraint that excludes
every plan containing the same conflict at any step, and the planner plans again.

    from tamp.loop import plan_with_conflicts
    result = plan_with_conflicts(scene, parse_goal("on b1 b2"), method="gnn-e")
"""
