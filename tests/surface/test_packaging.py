"""Installable by parts: the core runs with gtsam, numpy and scipy alone; a plug-in whose extra is missing
is not offered and, asked for, names the pip install in one line; constraints.txt is the installed set.

A fresh `pip install .` is too slow for the suite, so the core install is rebuilt from this environment:
a site folder that links only the distributions the core requires (and this package with its metadata),
run with `python -S` so nothing else is on the path, neither the modules nor their metadata.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import textwrap
from importlib.metadata import distribution
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from gtsam_fnlp import available_methods

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("gtsam_fnlp", "gnn", "manip_factors", "slam_demo")
EXTRA_MODULES = ("torch", "pinocchio", "coal", "rerun", "matplotlib", "ray", "example_robot_data", "tqdm")
TINY = """
import gtsam, numpy as np
from gtsam_fnlp import FactoredNLP, find_conflicts, save_nlp
sigma = gtsam.noiseModel.Isotropic.Sigma(2, 1e-3)
graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
for k in (1, 2):
    values.insert(k, gtsam.Point2(0.0, 0.0))
graph.add(gtsam.PriorFactorPoint2(1, gtsam.Point2(0, 0), sigma))
graph.add(gtsam.PriorFactorPoint2(1, gtsam.Point2(1, 0), sigma))  # key 1 cannot be at 0 and 1 at once
graph.add(gtsam.BetweenFactorPoint2(1, 2, gtsam.Point2(1, 0), sigma))
nlp = FactoredNLP.from_gtsam(graph, values)
"""


def _constraints_tool():
    """.ci/constraints.py, the script that writes constraints.txt."""
    spec = importlib.util.spec_from_file_location("constraints_tool", ROOT / ".ci" / "constraints.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _link_distribution(name: str, site: Path) -> None:
    """Link every top-level entry of installed distribution `name` (packages, libs, dist-info) into `site`."""
    dist = distribution(name)
    base = Path(dist.locate_file(""))
    for top in {Path(str(f)).parts[0] for f in dist.files or ()}:
        if top not in ("..", "__pycache__") and not (site / top).exists() and (base / top).exists():
            (site / top).symlink_to(base / top)


@pytest.fixture(scope="module")
def core_site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A site folder holding what `pip install .` alone installs: the core's requirements, this package, its metadata."""
    site = tmp_path_factory.mktemp("core-site")
    for name in _constraints_tool().closure("gtsam-fnlp", frozenset()):
        _link_distribution(name, site)
    for package in PACKAGES:
        (site / package).symlink_to(ROOT / package)
    own = distribution("gtsam-fnlp")
    meta = site / f"gtsam_fnlp-{own.version}.dist-info"
    meta.mkdir()
    (meta / "METADATA").write_text(own.read_text("METADATA") or own.read_text("PKG-INFO"))
    (meta / "entry_points.txt").write_text(own.read_text("entry_points.txt"))
    return site


def core_python(site: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run `code` in a Python that sees only the core install in `site`."""
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [sys.executable, "-S", "-c", code], check=False, cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def core_fnlp(site: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    return core_python(site, f"import sys; from gtsam_fnlp.cli import main; sys.exit(main({list(args)!r}))", cwd)


def test_the_core_alone_imports_and_finds_a_conflict(core_site: Path, tmp_path: Path) -> None:
    code = TINY + textwrap.dedent(f"""
        import importlib.util, json, sys
        absent = [m for m in {EXTRA_MODULES!r} if importlib.util.find_spec(m) is not None]
        assert not absent, f"the core site should not hold {{absent}}"
        found = find_conflicts(nlp, method="quickxplain", max_conflicts=3)
        save_nlp(nlp, "tiny.json")
        print(json.dumps({{"feasible": nlp.is_feasible(), "conflicts": [sorted(c.variables) for c in found],
                           "loaded": sorted(m for m in {EXTRA_MODULES!r} if m in sys.modules)}}))
    """)
    out = core_python(core_site, code, tmp_path)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == {"feasible": False, "conflicts": [[1]], "loaded": []}

    methods = core_fnlp(core_site, tmp_path, "methods")
    assert methods.returncode == 0, methods.stderr
    assert {"deletion", "quickxplain"} <= set(methods.stdout.split()) and not {"gnn", "expert"} & set(
        methods.stdout.split()
    )
    found = core_fnlp(core_site, tmp_path, "find", "tiny.json", "--json")
    assert found.returncode == 0, found.stderr
    assert [(c["variables"], c["constraints"]) for c in json.loads(found.stdout)["conflicts"]] == [([1], [0, 1])]
    info = core_fnlp(core_site, tmp_path, "info", "tiny.json", "--json")
    assert info.returncode == 0 and json.loads(info.stdout)["variables"] == 2, info.stderr
    usage = core_fnlp(core_site, tmp_path, "--help")
    listed = {line.split()[0] for line in usage.stdout.splitlines() if line.startswith("    ")}
    assert {"find", "info", "methods", "slam"} <= listed and not {
        "demo",
        "generate",
        "train",
        "evaluate",
        "bench",
        "plan",
    } & listed


def test_a_missing_extra_is_named_in_one_line(core_site: Path, tmp_path: Path) -> None:
    assert core_python(core_site, TINY + "save_nlp(nlp, 'tiny.json')", tmp_path).returncode == 0
    rebuilt = {"format": "gtsam-fnlp/1", "graph": None, "values": "", "builder": {"name": "manip", "spec": {}}}
    (tmp_path / "manip.json").write_text(json.dumps(rebuilt))  # an NLP that the manip builder rebuilds
    for args, extra in (
        (("find", "tiny.json", "--method", "gnn"), "learn"),
        (("find", "tiny.json", "--method", "expert"), "manip"),
        (("info", "manip.json"), "manip"),
        (("slam", "--dataset", "w100.graph", "--png", "out/slam.png"), "viz"),
        (("slam", "--dataset", "w100.graph", "--rrd", "out/slam.rrd"), "viz"),
        (("generate", "--setting", "tiny", "--n", "1", "--out", "d"), "manip"),
        (("demo",), "manip,learn,viz"),
        (("evaluate", "--help"), "learn"),
        (("plan",), "tamp,manip"),
    ):
        out = core_fnlp(core_site, tmp_path, *args)
        assert out.returncode in (1, 2) and out.stdout == "", (args, out.stderr)  # the CLI's input and usage errors
        assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
        assert f"pip install 'gtsam-fnlp[{extra}]'" in out.stderr, out.stderr
        assert out.stderr.startswith(f"fnlp {args[0]}: error: "), out.stderr
    assert not (tmp_path / "out").exists()  # fnlp slam refuses before it detects or writes anything
    code = TINY + textwrap.dedent("""
        from gtsam_fnlp.extras import MissingExtraError
        for action in (lambda: find_conflicts(nlp, method="gnn"), lambda: __import__("gtsam_fnlp.rerun_log")):
            try:
                action()
            except MissingExtraError as err:
                assert isinstance(err, ImportError)
                print(err)
    """)
    out = core_python(core_site, code, tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == [
        "method 'gnn' needs the learn extra: pip install 'gtsam-fnlp[learn]'",
        (
            "Rerun recordings (gtsam_fnlp.rerun_log) needs the viz extra: pip install 'gtsam-fnlp[viz]' (No module "
            "named 'rerun')"
        ),
    ]


BLOCKER = """
import sys
class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {blocked!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Blocked())
"""


def test_an_extra_whose_metadata_is_installed_but_import_fails_is_named_too(tmp_path: Path) -> None:
    code = BLOCKER.format(blocked=EXTRA_MODULES) + textwrap.dedent("""
        from gtsam_fnlp.cli import main
        sys.exit(main(["find", "nlp.json", "--method", "gnn"]))
    """)
    out = subprocess.run([sys.executable, "-c", TINY + "save_nlp(nlp, 'nlp.json')"], check=False, cwd=tmp_path)
    assert out.returncode == 0
    out = subprocess.run(
        [sys.executable, "-c", code], check=False, cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert out.returncode in (1, 2) and out.stderr.count("\n") == 1 and out.stderr.startswith("fnlp find: error: ")
    assert out.stderr.strip().endswith(
        "method 'gnn' needs the learn extra: pip install 'gtsam-fnlp[learn]' (No module named 'torch')"
    ), out.stderr


def test_the_full_install_offers_every_plugin() -> None:
    assert {"deletion", "quickxplain", "gnn", "expert"} <= set(available_methods())


def test_ranges_not_pins_and_constraints_hold_the_installed_set() -> None:
    requires = [Requirement(r) for r in distribution("gtsam-fnlp").requires]
    assert sorted(r.name for r in requires if r.marker is None) == ["gtsam", "numpy", "scipy"]
    assert not [str(r) for r in requires if any(s.operator == "==" for s in r.specifier)]
    pinned = dict(
        line.split("==")
        for line in (ROOT / "constraints.txt").read_text().splitlines()
        if line and not line.startswith("#")
    )
    assert pinned == _constraints_tool().closure(), "constraints.txt is stale: run `make constraints`"
    for r in requires:
        if r.name in pinned:
            assert r.specifier.contains(Version(pinned[r.name])), f"{r} excludes the tested {pinned[r.name]}"
