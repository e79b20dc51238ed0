"""Connected components of a hypergraph by union-find: shared by NLPs, records and learning."""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from typing import TypeVar

T = TypeVar("T", bound=Hashable)


def components(nodes: Sequence[T], edges: Iterable[Sequence[T]]) -> list[list[T]]:
    """Groups of `nodes` joined by `edges` (each a tuple of nodes), in order of first appearance."""
    parent = {n: n for n in nodes}

    def find(n: T) -> T:
        while parent[n] != n:
            parent[n] = parent[parent[n]]
            n = parent[n]
        return n

    for edge in edges:
        root = find(edge[0])
        for n in edge[1:]:
            other = find(n)
            if other != root:
                parent[other] = root
    groups: dict[T, list[T]] = {}
    for n in nodes:
        groups.setdefault(find(n), []).append(n)
    return list(groups.values())
