"""Shortest cycles for a loop closure: bounded bidirectional BFS over the trusted edges."""

from __future__ import annotations

from collections.abc import Set


def shortest_path(
    adjacency: dict[int, set[int]], source: int, target: int, max_hops: int, banned: Set[int] = frozenset()
) -> list[int] | None:
    """Fewest-hop path source→target of at most `max_hops` edges avoiding `banned` poses, else None.

    Bidirectional breadth-first search, always growing the smaller frontier, so the cost
    is about two balls of half the path length instead of one of the whole.
    """
    if source == target:
        return [source]
    parents = ({source: None}, {target: None})
    frontiers = ([source], [target])
    hops = 0
    while frontiers[0] and frontiers[1] and hops < max_hops:
        side = 0 if len(frontiers[0]) <= len(frontiers[1]) else 1
        mine, other = parents[side], parents[1 - side]
        nxt: list[int] = []
        for u in frontiers[side]:
            for w in adjacency.get(u, ()):
                if w in mine or w in banned:
                    continue
                mine[w] = u
                if w in other:
                    return _join(parents, w)
                nxt.append(w)
        frontiers = (nxt, frontiers[1]) if side == 0 else (frontiers[0], nxt)
        hops += 1
    return None


def _join(parents: tuple[dict[int, int | None], dict[int, int | None]], meet: int) -> list[int]:
    left: list[int] = []
    u: int | None = meet
    while u is not None:
        left.append(u)
        u = parents[0][u]
    left.reverse()
    u = parents[1][meet]
    while u is not None:
        left.append(u)
        u = parents[1][u]
    return left
