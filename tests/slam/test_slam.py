"""SLAM demo: wrong loop closures of gtsam's pose graphs found as minimal conflicts."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys

import pytest

from gtsam_fnlp import FeasibilityOracle, verify_conflict
from slam_demo.detect import _judge, _State, detect
from slam_demo.io import LOOP_CLOSURE, ODOMETRY, PoseGraphFormatError, load
from slam_demo.nlp import LINK, build_nlp, closure_key
from slam_demo.pipeline import Run, prepare, run

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def w100() -> Run:
    return run("w100.graph", outliers=10, seed=0)


@pytest.fixture(scope="module")
def w100_heavy() -> Run:
    """20 % of w100's loop closures wrong (40 of 241): where cycle-based trust used to break."""
    return run("w100.graph", outliers=40, seed=0)


@pytest.fixture(scope="module")
def w100_grouped() -> Run:
    """Vertigo's hard case: local groups of 4 mutually consistent wrong closures."""
    return run("w100.graph", outliers=20, seed=3, mode="local", group_size=4)


@pytest.fixture(scope="module")
def toy() -> Run:
    return run("noisyToyGraph.txt", outliers=2, seed=1, spread=3.0)


def test_loaders_classify_edges() -> None:
    for name, poses, closures in [("w100.graph", 100, 201), ("noisyToyGraph.txt", 4, 2), ("pose3example.txt", 5, 2)]:
        g = load(name)
        assert len(g.keys) == poses and len(g.loop_closures) == closures
        assert all((abs(e.i - e.j) == 1) == (e.kind == ODOMETRY) for e in g.edges)
    sphere = load("sphere2500.txt")  # no VERTEX lines: initial poses composed along odometry
    assert sphere.is3d and len(sphere.keys) == 2500


@pytest.mark.parametrize("fixture", ["w100", "w100_heavy", "w100_grouped", "toy"])
def test_precision_recall_on_seed(fixture: str, request: pytest.FixtureRequest) -> None:
    result: Run = request.getfixturevalue(fixture)
    precision, recall = result.scores()
    assert precision >= 0.95 and recall >= 0.95, (precision, recall)
    assert result.detection.consistent_after
    assert not result.detection.untested


def test_clean_graph_flags_nothing() -> None:
    result = run("w100.graph")
    assert result.detection.flagged == [] and result.detection.consistent_after


@pytest.mark.parametrize("fixture", ["w100", "w100_heavy", "toy"])
def test_conflicts_are_minimal(fixture: str, request: pytest.FixtureRequest) -> None:
    """Every reported conflict, checked by the core: infeasible, and feasible without any one variable.

    The check solves with the core's default effort (two restarts from perturbed values), more
    than the detector spends, so a conflict cannot be an artefact of a short LM run.
    """
    result: Run = request.getfixturevalue(fixture)
    nlp = result.detection.nlp
    strict = nlp.config.replace(restarts={"count": 2}, lm={"stall_window": 10, "max_iterations": 100})
    oracle = FeasibilityOracle(nlp, config=strict, infer=False)
    flagged = set(result.detection.flagged)
    assert result.detection.conflicts
    assert flagged <= {n for c in result.detection.conflicts for n in flagged if closure_key(n) in c.variables}
    for c in result.detection.conflicts:
        check = verify_conflict(nlp, c.variables, oracle)
        assert check.ok, (sorted(c.variables), check)
        assert any(closure_key(n) in c.variables for n in flagged)  # each conflict blames a flagged closure
        assert all(nlp.constraints[i].kind in (ODOMETRY, LOOP_CLOSURE, "prior", LINK) for i in c.constraints)


def test_malformed_g2o_names_the_line(tmp_path) -> None:
    path = tmp_path / "bad.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1.0 0.0 zero 1 0 0 1 0 1\n", encoding="utf-8")
    with pytest.raises(PoseGraphFormatError, match=r"bad\.g2o:3: EDGE_SE2 field 'zero' is not a number"):
        load(str(path))
    path.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n", encoding="utf-8")
    with pytest.raises(PoseGraphFormatError, match=r":2: edge 0-1 uses undefined vertex 1"):
        load(str(path))
    path.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0\n", encoding="utf-8")
    with pytest.raises(PoseGraphFormatError, match=r":2: VERTEX_SE2 needs 4 fields"):
        load(str(path))


def test_recording_read_back(w100: Run, tmp_path) -> None:
    from gtsam_fnlp.rerun_log import (
        conflict_color,
        recording_entities,
        recording_rows,
        recording_texts,
        rgba32,
    )
    from slam_demo.viz import TIMELINE, first_conflict, save_png, save_rrd

    rrd, png = str(tmp_path / "slam.rrd"), str(tmp_path / "slam.png")
    save_rrd(w100, rrd)
    save_png(w100, png)
    entities = recording_entities(rrd)
    for expected in ["/world/trajectory", "/world/poses", "/world/loop_closures/kept", "/world/loop_closures/rejected"]:
        assert entities[expected].times(TIMELINE) == {0, 1}, expected  # before and after
    before, after = recording_texts(rrd, "/log/stage")
    assert before.startswith("before: all") and after.startswith("after: 10 flagged loop closures removed")
    (_, start), (_, end) = sorted(recording_rows(rrd, "/world/poses", "Points2D:positions", TIMELINE))
    assert start != end  # the raw optimisation and the cleaned one place the poses apart
    conflicts = w100.detection.conflicts
    for i in range(len(conflicts)):
        (_, (color,)), _ = recording_rows(rrd, f"/world/conflicts/{i}", "Points2D:colors", TIMELINE)
        assert color == rgba32(conflict_color(i)) and entities[f"/world/conflicts/{i}/closures"].times(TIMELINE) == {
            0,
            1,
        }
    assert len({conflict_color(i) for i in range(len(conflicts))}) == len(conflicts)  # each its own colour
    (_, colors), _ = recording_rows(rrd, "/world/loop_closures/rejected", "LineStrips2D:colors", TIMELINE)
    owner = first_conflict(w100)
    assert colors == [rgba32(conflict_color(owner[n])) for n in sorted(owner)]
    assert len(recording_texts(rrd, "/log")) == len(w100.detection.flagged)
    assert os.path.getsize(png) > 10_000


def test_cli_json() -> None:
    cmd = [
        sys.executable,
        "-m",
        "slam_demo.cli",
        "slam",
        "--dataset",
        "w100.graph",
        "--outliers",
        "5",
        "--seed",
        "0",
        "--json",
    ]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True, timeout=120)
    doc = json.loads(out.stdout)
    assert {"flagged_edges", "conflicts", "solves", "seconds", "precision", "recall"} <= set(doc)
    assert all(len(pair) == 2 for pair in doc["flagged_edges"])
    assert all({"keys", "factors", "loop_closures"} <= set(c) for c in doc["conflicts"])
    assert doc["precision"] >= 0.95 and doc["recall"] >= 0.95
    flagged = {tuple(p) for p in doc["flagged_edges"]}
    assert flagged <= {tuple(p) for c in doc["conflicts"] for p in c["loop_closures"]}
    assert doc["solves"] > 0 and out.stderr


def test_trusted_graph_paths_are_shortest_trusted_and_avoid_banned_poses() -> None:
    """Long paths come from Dijkstra over the switched CSR matrix: as short as the BFS's, on trusted edges only."""
    import random

    from slam_demo.search import EXACT_HOPS, TrustedGraph, shortest_path

    g = load("w100.graph")
    graph = TrustedGraph(g.keys, [(e.i, e.j) for e in g.edges])
    rng = random.Random(0)
    for e in g.edges:  # odometry and a tenth of the closures trusted: many paths longer than EXACT_HOPS
        if e.kind == ODOMETRY or rng.random() < 0.1:
            graph.switch(e.i, e.j, True)
    longer = 0
    for e in g.edges:
        banned: frozenset[int] = frozenset()
        for limit in (5, 40, 200):
            bfs = shortest_path(graph.adjacency, e.i, e.j, limit, banned)
            path = graph.path(e.i, e.j, limit, banned)
            assert (bfs is None) == (path is None), (e, limit)
            if path is None:
                continue
            assert len(path) == len(bfs) and path[0] == e.i and path[-1] == e.j
            assert all(q in graph.adjacency[p] for p, q in itertools.pairwise(path))
            assert not set(path[1:-1]) & banned
            longer += len(path) - 1 > EXACT_HOPS
            banned = frozenset(path[1:-1])
    assert longer > 20
    a, b = g.edges[0].i, g.edges[0].j
    graph.switch(a, b, False)  # switched off: the edge is in no path, and the matrix is as it was after
    assert graph.path(a, b, 200) != [a, b] and b not in graph.adjacency[a]


def test_dijkstra_switches_off_every_edge_of_a_banned_pose_and_back_on() -> None:
    """A long path avoiding banned poses is the one of a search on a copy whose banned rows are switched off,
    and the matrix is as it was afterwards."""
    import random

    import numpy as np
    from scipy.sparse.csgraph import dijkstra

    from slam_demo.search import EXACT_HOPS, OFF, TrustedGraph

    g = load("w100.graph")
    graph = TrustedGraph(g.keys, [(e.i, e.j) for e in g.edges])
    rng = random.Random(1)
    for e in g.edges:  # odometry and a few closures trusted: paths of tens of hops
        if e.kind == ODOMETRY or rng.random() < 0.03:
            graph.switch(e.i, e.j, True)
    before = graph._matrix.data.copy()
    longer = 0
    for _ in range(100):
        a, b = rng.sample(g.keys, 2)
        banned = frozenset(rng.sample(g.keys, 1)) - {a, b}
        found = graph._dijkstra(a, b, 200, banned)
        matrix = graph._matrix.copy()
        for k in banned:
            matrix.data[matrix.indptr[graph._index[k]] : matrix.indptr[graph._index[k] + 1]] = OFF
        s, t = graph._index[a], graph._index[b]
        dist, pred = dijkstra(matrix, directed=True, indices=s, limit=200.0, return_predecessors=True)
        if not dist[t] <= 200:
            assert found is None
            continue
        out = [t]
        while out[-1] != s:
            out.append(int(pred[out[-1]]))
        assert found == [graph.keys[n] for n in reversed(out)]
        longer += len(found) - 1 > EXACT_HOPS
    assert longer > 5 and np.array_equal(graph._matrix.data, before)  # banned poses are switched back on


def test_out_of_reach_stop_flags_the_same_closures(w100_heavy: Run) -> None:
    """The cycle solves' out-of-reach stop (`LMConfig.stop_out_of_reach`, on in `slam_demo.nlp`) only ends
    inconsistent cycles sooner: run to convergence instead, every solve gives the same verdict."""
    converged = detect(w100_heavy.graph, solver={"lm": {"stop_out_of_reach": False}})
    assert converged.flagged == w100_heavy.detection.flagged
    assert converged.solves == w100_heavy.detection.solves


def test_one_significant_failure_distrusts_and_blames_a_wrong_closure() -> None:
    """A wrong closure whose first cycle fails far beyond the stricter confidence is distrusted on that cycle
    alone, and blamed for it; an inlier's cycle passes."""
    graph, planted = prepare("w100.graph", outliers=1, seed=0)
    assert planted is not None
    (wrong,) = planted
    state = _State(graph, build_nlp(graph))
    for n in graph.loop_closures:
        if n != wrong:
            state.trust(n)
    hops, failed, distrust = _judge(state, wrong, 100, 3)
    assert (hops, len(failed), distrust) == (0, 1, True)
    assert state.singled == {wrong}
    inlier = next(n for n in graph.loop_closures if n != wrong)
    state.untrust(inlier)
    assert _judge(state, inlier, 100, 3)[0] > 0


def test_edge2_information_in_either_order(tmp_path) -> None:
    """EDGE2 files store their matrix in TORO's order (w10000.graph) or in g2o's (w20000.txt); the order in which
    every diagonal is positive is the file's, read as gtsam reads EDGE2 (a covariance), and a line positive in
    neither is named."""
    path = tmp_path / "g2o_order.txt"
    path.write_text("EDGE2 0 1 1 0 0 4 0 0 4 0 100\nEDGE2 1 2 1 0 0 4 0 0 4 0 100\n", encoding="utf-8")
    graph = load(str(path))
    assert [list(e.noise.sigmas()) for e in graph.edges] == [[2.0, 2.0, 10.0]] * 2
    path.write_text("EDGE2 0 1 1 0 0 4 0 4 100 0 0\n", encoding="utf-8")  # TORO: xx xy yy tt xt yt
    assert list(load(str(path)).edges[0].noise.sigmas()) == [2.0, 2.0, 10.0]
    path.write_text("EDGE2 0 1 1 0 0 4 0 4 100 0 0\nEDGE2 1 2 1 0 0 4 0 0 4 0 100\nEDGE2 2 3 1 0 0 0 0 0 1 0 1\n")
    with pytest.raises(PoseGraphFormatError, match=r"neither order: in TORO's, .*:2: .* edge 1-2 .*; in g2o's, .*:1:"):
        load(str(path))
    assert len(load("w20000.txt").loop_closures) == 6771
