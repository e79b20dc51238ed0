"""Shortest cycles for a loop closure: bounded bidirectional BFS for short ones, Dijkstra over a switched CSR matrix for long ones."""

from __future__ import annotations

from collections.abc import Iterable, Sequence, Set

import numpy as np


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


OFF = 1e9  # the weight of an edge switched off: beyond any hop limit, so no path within the limit uses it
EXACT_HOPS = 8  # paths up to this many hops come from the breadth-first search as they always did


class TrustedGraph:
    """The trusted edges among a fixed set of candidate pose pairs, switched on and off, and their shortest paths.

    Short paths (up to `EXACT_HOPS` hops, nearly all of them once trust is dense) come from the
    bidirectional BFS over `adjacency`. Longer ones, and searches that find none, come from scipy's
    Dijkstra (unit weights, stopped at the hop limit) over one CSR matrix of every candidate pair,
    built once: a switched-off edge weighs `OFF`, and a banned pose's outgoing edges are switched off
    for the one search, so nothing is rebuilt per call. In Python such a search walked balls of
    thousands of poses per closure; on w10000 with 5 % wrong closures it was 80 % of the detector's time.
    A long path is as short as the BFS's, but where several are, Dijkstra may pick another one.
    """

    def __init__(self, keys: Sequence[int], pairs: Iterable[tuple[int, int]]) -> None:
        from scipy.sparse import csr_matrix

        self.keys = list(keys)
        self._index = {k: n for n, k in enumerate(self.keys)}
        self.adjacency: dict[int, set[int]] = {k: set() for k in self.keys}
        distinct = sorted({(min(p, q), max(p, q)) for p, q in pairs if p != q})
        a = np.array([self._index[p] for p, _ in distinct], dtype=np.int64)
        b = np.array([self._index[q] for _, q in distinct], dtype=np.int64)
        rows, cols = np.concatenate([a, b]), np.concatenate([b, a])  # both directions of every pair
        order = np.lexsort((cols, rows))  # CSR's own order of its entries: by row, then by column
        slot = np.empty_like(order)
        slot[order] = np.arange(len(order))  # entry -> its position in the matrix's data
        n, half = len(self.keys), len(distinct)
        self._matrix = csr_matrix((np.full(len(order), OFF), (rows[order], cols[order])), shape=(n, n))
        self._slots = {pair: (int(slot[m]), int(slot[m + half])) for m, pair in enumerate(distinct)}

    def switch(self, p: int, q: int, on: bool) -> None:
        """Trust (`on`) or distrust the edge p–q, a candidate pair (a self-loop is on no shortest path: ignored)."""
        if p == q:
            return
        a, b = self._slots[(p, q) if p < q else (q, p)]
        self._matrix.data[a] = self._matrix.data[b] = 1.0 if on else OFF
        if on:
            self.adjacency[p].add(q)
            self.adjacency[q].add(p)
        else:
            self.adjacency[p].discard(q)
            self.adjacency[q].discard(p)

    def path(self, source: int, target: int, max_hops: int, banned: Set[int] = frozenset()) -> list[int] | None:
        """Fewest-hop trusted path source→target of at most `max_hops` edges avoiding `banned` poses, else None."""
        path = shortest_path(self.adjacency, source, target, min(max_hops, EXACT_HOPS), banned)
        if path is not None or max_hops <= EXACT_HOPS:
            return path
        return self._dijkstra(source, target, max_hops, banned)

    def _dijkstra(self, source: int, target: int, max_hops: int, banned: Set[int]) -> list[int] | None:
        from scipy.sparse.csgraph import dijkstra

        m, index = self._matrix, self._index
        blocked = np.array([index[b] for b in banned if b != source and b != target and b in index], dtype=np.int64)
        slots = _row_slots(m.indptr, blocked) if len(blocked) else None
        saved = m.data[slots] if slots is not None else None
        if slots is not None:
            m.data[slots] = OFF
        try:
            s, t = index[source], index[target]
            dist, pred = dijkstra(m, directed=True, indices=s, limit=float(max_hops), return_predecessors=True)
        finally:
            if slots is not None:
                m.data[slots] = saved
        if not dist[t] <= max_hops:
            return None
        out = [t]
        while out[-1] != s:
            out.append(int(pred[out[-1]]))
        return [self.keys[n] for n in reversed(out)]


def _row_slots(indptr: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The positions in a CSR matrix's data of every entry of `rows` (the outgoing edges of those nodes)."""
    starts, ends = indptr[rows], indptr[rows + 1]
    lengths = ends - starts
    offsets = np.repeat(starts - np.cumsum(lengths) + lengths, lengths)
    return offsets + np.arange(int(lengths.sum()))
