"""Pose graphs from g2o and gtsam/TORO files: validated line by line, then parsed by gtsam.

gtsam's own parser errors ("load2D::readNoiseModel looks like ...") do not say where a file
is broken, so every line is checked here first and a bad one raises `PoseGraphFormatError`
naming the file and line number. Edges between consecutive keys are odometry, the rest
loop closures.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import gtsam

from gtsam_fnlp import FileFormatError

ODOMETRY = "odometry"
LOOP_CLOSURE = "loop_closure"
DATASETS = ("w100.graph", "w10000.graph", "noisyToyGraph.txt", "sphere2500.txt", "pose3example.txt")

# record tag -> (2D or 3D, number of numeric fields after the tag, is a vertex)
_RECORDS: dict[str, tuple[int, int, bool]] = {
    "VERTEX_SE2": (2, 4, True),
    "VERTEX2": (2, 4, True),
    "EDGE_SE2": (2, 2 + 3 + 6, False),
    "EDGE2": (2, 2 + 3 + 6, False),
    "VERTEX_SE3:QUAT": (3, 8, True),
    "VERTEX3": (3, 7, True),
    "EDGE_SE3:QUAT": (3, 2 + 7 + 21, False),
    "EDGE3": (3, 2 + 6 + 21, False),
}
_IGNORED = {"EQUIV", "FIX"}  # TORO equivalences and g2o gauge fixes carry no measurement
# Indices of the information matrix's diagonal within each edge record's info fields.
_INFO_DIAGONAL = {
    "EDGE_SE2": (0, 3, 5),  # g2o upper triangle xx xy xt yy yt tt
    "EDGE2": (0, 2, 3),  # TORO order xx xy yy tt xt yt
    "EDGE_SE3:QUAT": (0, 6, 11, 15, 18, 20),
    "EDGE3": (0, 6, 11, 15, 18, 20),
}
# EDGE2 files come in both orders: w10000.graph's matrices are in TORO's, w20000.txt's in g2o's. A file whose every
# EDGE2 line has a positive diagonal in TORO's order is read in it, else in g2o's if that holds; either way as gtsam's
# load2D reads EDGE2 by default, the entries as a covariance (its NoiseFormatGRAPH; NoiseFormatCOV for g2o's order).
_G2O_ORDER = (0, 3, 5)


class PoseGraphFormatError(FileFormatError):
    """A pose-graph file that cannot be read; the message names the file and the line."""


@dataclass(frozen=True)
class Edge:
    """One relative-pose measurement T_i⁻¹T_j between poses `i` and `j`."""

    i: int
    j: int
    measured: gtsam.Pose2 | gtsam.Pose3
    noise: gtsam.noiseModel.Base
    kind: str  # ODOMETRY or LOOP_CLOSURE
    injected: bool = False  # True for outliers planted by `outliers.inject_outliers`

    def factor(self) -> gtsam.NonlinearFactor:
        """The built-in C++ BetweenFactor for this edge (fast to linearize)."""
        cls = gtsam.BetweenFactorPose3 if isinstance(self.measured, gtsam.Pose3) else gtsam.BetweenFactorPose2
        return cls(self.i, self.j, self.measured, self.noise)


@dataclass(frozen=True)
class PoseGraph:
    """Poses (initial estimates) and relative-pose edges of a 2D or 3D SLAM problem."""

    name: str
    is3d: bool
    initial: gtsam.Values
    edges: tuple[Edge, ...]
    meta: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        """A pose's tangent dimension, so each edge's rows: 6 in 3-D, 3 in 2-D."""
        return 6 if self.is3d else 3

    @property
    def keys(self) -> list[int]:
        return sorted(int(k) for k in self.initial.keys())

    @property
    def loop_closures(self) -> list[int]:
        """Indices (into `edges`) of the loop closures."""
        return [n for n, e in enumerate(self.edges) if e.kind == LOOP_CLOSURE]

    @property
    def odometry(self) -> list[int]:
        return [n for n, e in enumerate(self.edges) if e.kind == ODOMETRY]

    def with_edges(self, extra: Sequence[Edge], suffix: str = "") -> PoseGraph:
        """A copy with `extra` edges appended (the originals keep their indices)."""
        return replace(self, name=self.name + suffix, edges=self.edges + tuple(extra))

    def without(self, removed: Sequence[int]) -> PoseGraph:
        """A copy without the edges at indices `removed`."""
        drop = set(removed)
        return replace(self, edges=tuple(e for n, e in enumerate(self.edges) if n not in drop))

    def factor_graph(self) -> gtsam.NonlinearFactorGraph:
        """The edges as BetweenFactors, in edge order (factor n = edge n)."""
        graph = gtsam.NonlinearFactorGraph()
        for e in self.edges:
            graph.push_back(e.factor())
        return graph


def resolve(name_or_path: str) -> str:
    """A path on disk for a file or one of gtsam's shipped datasets (w100.graph, ...)."""
    if os.path.isdir(name_or_path):
        raise PoseGraphFormatError(f"{name_or_path}: is a folder, not a pose-graph file")
    if os.path.exists(name_or_path):
        return name_or_path
    try:
        return gtsam.findExampleDataFile(name_or_path)
    except (FileNotFoundError, RuntimeError) as exc:  # gtsam 4.3 raises FileNotFoundError, older ones RuntimeError
        raise PoseGraphFormatError(
            f"{name_or_path!r} is neither a file nor a gtsam dataset (shipped: {', '.join(DATASETS)})"
        ) from exc


def validate(path: str) -> tuple[int, list[str], bool]:
    """Check every line of a pose-graph file; return its dimension (2 or 3), the record tags seen, and whether
    its EDGE2 matrices are in g2o's order (`_G2O_ORDER`)."""
    dim: int | None = None
    toro_bad: str | None = None  # the first EDGE2 line whose diagonal is not positive in TORO's order
    g2o_bad: str | None = None  # ... in g2o's
    vertices: set[int] = set()
    edges: list[tuple[int, int, int]] = []
    tags: list[str] = []
    with open(path, encoding="utf-8", errors="replace") as f:
        for lineno, line in enumerate(f, start=1):
            tokens = line.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            tag = tokens[0]
            where = f"{path}:{lineno}"
            if tag in _IGNORED:
                continue
            if tag not in _RECORDS:
                raise PoseGraphFormatError(
                    f"{where}: unsupported record {tag!r} (pose graphs only: {', '.join(_RECORDS)})"
                )
            rdim, count, is_vertex = _RECORDS[tag]
            if dim is None:
                dim = rdim
            elif dim != rdim:
                raise PoseGraphFormatError(f"{where}: {tag} is a {rdim}D record in a {dim}D file")
            fields = tokens[1:]
            if len(fields) != count:
                raise PoseGraphFormatError(f"{where}: {tag} needs {count} fields after the tag, found {len(fields)}")
            ids = fields[:1] if is_vertex else fields[:2]
            if not all(_is_int(t) for t in ids):
                raise PoseGraphFormatError(f"{where}: {tag} ids must be non-negative integers, got {' '.join(ids)}")
            try:
                numbers = [float(t) for t in fields[len(ids) :]]
            except ValueError:
                bad = next(t for t in fields[len(ids) :] if not _is_float(t))
                raise PoseGraphFormatError(f"{where}: {tag} field {bad!r} is not a number") from None
            if not all(math.isfinite(x) for x in numbers):
                raise PoseGraphFormatError(f"{where}: {tag} contains NaN or inf")
            if is_vertex:
                key = int(ids[0])
                if key in vertices:
                    raise PoseGraphFormatError(f"{where}: vertex {key} defined twice")
                vertices.add(key)
            else:
                i, j = int(ids[0]), int(ids[1])
                if i == j:
                    raise PoseGraphFormatError(f"{where}: edge {i}-{j} connects a pose to itself")
                info = numbers[-21:] if rdim == 3 else numbers[-6:]
                bad = f"{where}: information matrix of edge {i}-{j} is not positive definite"
                positive = all(info[d] > 0.0 for d in _INFO_DIAGONAL[tag])
                if tag != "EDGE2" and not positive:
                    raise PoseGraphFormatError(bad)
                if tag == "EDGE2":  # either order may be the file's: the first line each one fails is kept
                    toro_bad = toro_bad or (None if positive else bad)
                    g2o_bad = g2o_bad or (None if all(info[d] > 0.0 for d in _G2O_ORDER) else bad)
                edges.append((lineno, i, j))
            tags.append(tag)
    if dim is None or not edges:
        raise PoseGraphFormatError(f"{path}: no pose-graph edges found")
    if toro_bad is not None and g2o_bad is not None:
        raise PoseGraphFormatError(f"EDGE2 matrices fit neither order: in TORO's, {toro_bad}; in g2o's, {g2o_bad}")
    if vertices:
        for lineno, i, j in edges:
            missing = [k for k in (i, j) if k not in vertices]
            if missing:
                raise PoseGraphFormatError(f"{path}:{lineno}: edge {i}-{j} uses undefined vertex {missing[0]}")
    return dim, sorted(set(tags)), toro_bad is not None


def load(name_or_path: str) -> PoseGraph:
    """Validate, then parse with gtsam (load2D / readG2o / load3D); compose missing initial poses."""
    path = resolve(name_or_path)
    dim, tags, g2o_order = validate(path)
    if dim == 2 and "EDGE_SE2" in tags:
        graph, values = gtsam.readG2o(path, False)
    elif dim == 2:
        noise = gtsam.NoiseFormat.NoiseFormatCOV if g2o_order else gtsam.NoiseFormat.NoiseFormatAUTO
        graph, values = gtsam.load2D(path, None, 0, False, True, noise)
    else:
        graph, values = gtsam.readG2o(path, True) if "EDGE_SE3:QUAT" in tags else gtsam.load3D(path)
    edges = []
    for n in range(graph.size()):
        f = graph.at(n)
        i, j = (int(k) for k in f.keys())
        kind = ODOMETRY if abs(i - j) == 1 else LOOP_CLOSURE
        edges.append(Edge(i, j, f.measured(), f.noiseModel(), kind))
    initial = _complete_initial(values, edges, dim == 3, path)
    return PoseGraph(os.path.basename(path), dim == 3, initial, tuple(edges), {"path": path})


def _complete_initial(values: gtsam.Values, edges: list[Edge], is3d: bool, path: str) -> gtsam.Values:
    """Initial values for every pose: the file's, else composed along the edges from the first key."""
    out = gtsam.Values(values)
    keys = sorted({k for e in edges for k in (e.i, e.j)})
    at = out.atPose3 if is3d else out.atPose2
    if not out.exists(keys[0]):
        out.insert(keys[0], gtsam.Pose3() if is3d else gtsam.Pose2())
    pending = sorted(edges, key=lambda e: (min(e.i, e.j), max(e.i, e.j)))
    changed = True
    while changed:
        changed = False
        for e in pending:
            if out.exists(e.i) and not out.exists(e.j):
                out.insert(e.j, at(e.i).compose(e.measured))
                changed = True
            elif out.exists(e.j) and not out.exists(e.i):
                out.insert(e.i, at(e.j).compose(e.measured.inverse()))
                changed = True
    missing = [k for k in keys if not out.exists(k)]
    if missing:
        raise PoseGraphFormatError(f"{path}: pose {missing[0]} is not connected to pose {keys[0]}")
    return out


def relative_error(edge: Edge, values: gtsam.Values) -> float:
    """Squared Mahalanobis distance of `edge`'s measurement from the relative pose in `values`."""
    return 2.0 * float(edge.factor().error(values))


def _is_int(token: str) -> bool:
    return token.isdigit()


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


__all__ = [
    "DATASETS",
    "LOOP_CLOSURE",
    "ODOMETRY",
    "Edge",
    "PoseGraph",
    "PoseGraphFormatError",
    "load",
    "relative_error",
    "resolve",
    "validate",
]
