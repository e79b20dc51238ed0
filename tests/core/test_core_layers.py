"""The core's modules import one another without a circle, lazy imports included, and import no domain, robot or network."""

from __future__ import annotations

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / "gtsam_fnlp"
# what the core may not import: the domains, robots and networks (rerun, its [viz] extra, it may)
DOMAINS = ("manip_factors", "gnn", "slam_demo", "tamp", "torch", "pinocchio", "coal")


def _module(path: Path) -> str:
    parts = path.relative_to(CORE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module `path` imports at run time, inside functions too (not under `if TYPE_CHECKING:`)."""
    tree = ast.parse(path.read_text())
    typing_only = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING"
        for n in ast.walk(node)
    }
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_the_core_has_no_import_circle_and_no_domain() -> None:
    modules = {_module(p): p for p in CORE.rglob("*.py")}
    graph = {m: {d for d in _imports(p) if d in modules and d != m} for m, p in modules.items()}
    for m, p in modules.items():
        foreign = sorted(d for d in _imports(p) if d.split(".")[0] in DOMAINS)
        assert not foreign, f"{m} imports {foreign}"
    # the package's __init__ gathers the public API from every module; below it, the modules form layers
    layered = {m: deps - {"gtsam_fnlp"} for m, deps in graph.items() if m != "gtsam_fnlp"}
    done: set[str] = set()
    while len(done) < len(layered):
        ready = {m for m, deps in layered.items() if m not in done and deps <= done | {"gtsam_fnlp"}}
        assert ready, f"an import circle among {sorted(set(layered) - done)}"
        done |= ready
