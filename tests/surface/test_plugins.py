"""A broken plug-in is left out with one warning naming it; the rest of `fnlp` works.

The plug-ins are real: modules and a ``*.dist-info/entry_points.txt`` in a folder on PYTHONPATH, where
`importlib.metadata` finds them as it finds any installed distribution's.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from gtsam_fnlp import MissingExtraError, PluginError
from gtsam_fnlp.extras import load_plugin

ROOT = Path(__file__).resolve().parents[2]
MODULES = {
    "raises_at_import": "raise RuntimeError('boom at import')\n",
    "bad_syntax": "def add_parser(subparsers:\n",
    "raises_in_add_parser": textwrap.dedent("""
        def add_parser(subparsers):
            subparsers.add_parser("half", help="added before the error")
            raise KeyError("no such option")
    """),
    "needs_an_absent_package": "import gtsam_fnlp_absent_dependency\n",
}
ENTRY_POINTS = """
[gtsam_fnlp.cli]
boom = raises_at_import:add_parser
syntax = bad_syntax:add_parser
half = raises_in_add_parser:add_parser
half-too = raises_in_add_parser:add_parser
"""
WARNINGS = [  # one per broken add_parser, in the order of the subcommands' names
    (
        "fnlp: warning: plug-in 'boom' (raises_at_import:add_parser) fails to load: RuntimeError: boom at import; "
        "its subcommands are left out"
    ),
    (
        "fnlp: warning: plug-in 'half' (raises_in_add_parser:add_parser) fails to add its subcommands: "
        "KeyError: 'no such option'; its subcommands are left out"
    ),
    (
        "fnlp: warning: plug-in 'syntax' (bad_syntax:add_parser) fails to load: SyntaxError: '(' was never closed "
        "(bad_syntax.py, line 1); its subcommands are left out"
    ),
]


@pytest.fixture(scope="module")
def plugins(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder holding the broken plug-ins' modules and the distribution metadata that declares them."""
    root = tmp_path_factory.mktemp("plugins")
    for name, source in MODULES.items():
        (root / f"{name}.py").write_text(source)
    meta = root / "broken_plugins-0.1.dist-info"
    meta.mkdir()
    (meta / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugins\nVersion: 0.1\n")
    (meta / "entry_points.txt").write_text(ENTRY_POINTS)
    return root


def fnlp(plugins: Path, *args: str) -> subprocess.CompletedProcess:
    """`fnlp ARGS` with the broken plug-ins installed."""
    return subprocess.run(
        [sys.executable, "-m", "gtsam_fnlp.cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=ROOT,
        env={"PYTHONPATH": str(plugins), "PATH": "/usr/bin:/bin"},
    )


def test_a_broken_plugin_is_left_out_with_one_warning_and_the_rest_works(plugins: Path) -> None:
    out = fnlp(plugins, "methods")
    assert out.returncode == 0, out.stderr
    assert {"deletion", "quickxplain"} <= set(out.stdout.split())
    assert out.stderr.splitlines() == WARNINGS
    usage = fnlp(plugins, "--help")
    listed = {line.split()[0] for line in usage.stdout.splitlines() if line.startswith("    ")}
    assert usage.returncode == 0 and {"find", "slam"} <= listed and not {"boom", "syntax", "half", "half-too"} & listed


def test_running_a_broken_subcommand_names_its_error(plugins: Path) -> None:
    out = fnlp(plugins, "boom", "--anything")
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr.splitlines() == [
        *WARNINGS,
        ("fnlp boom: error: plug-in 'boom' (raises_at_import:add_parser) fails to load: RuntimeError: boom at import"),
    ]
    out = fnlp(plugins, "half")  # what the broken add_parser added before it raised is taken out again
    assert out.returncode == 1 and out.stderr.splitlines()[-1].startswith("fnlp half: error: plug-in 'half' "), (
        out.stderr
    )


def test_load_plugin_tells_a_missing_extra_from_a_broken_plugin(plugins: Path, monkeypatch) -> None:
    monkeypatch.syspath_prepend(str(plugins))
    broken = EntryPoint("boom", "raises_at_import:add_parser", "gtsam_fnlp.cli")
    with pytest.raises(
        PluginError,
        match=r"plug-in 'boom' \(raises_at_import:add_parser\) fails to load: "
        r"RuntimeError: boom at import",
    ) as caught:
        load_plugin(broken, "this command")
    assert isinstance(caught.value.__cause__, RuntimeError)
    absent = EntryPoint("absent", "needs_an_absent_package:thing [viz]", "gtsam_fnlp.methods")
    with pytest.raises(
        MissingExtraError,
        match=r"method 'absent' needs the viz extra: pip install 'gtsam-fnlp\[viz\]' "
        r"\(No module named 'gtsam_fnlp_absent_dependency'\)",
    ):
        load_plugin(absent, "method 'absent'")
    own = EntryPoint("own", "gtsam_fnlp.no_such_module:thing", "gtsam_fnlp.methods")  # a missing own module: a bug
    with pytest.raises(PluginError, match=r"No module named 'gtsam_fnlp\.no_such_module'"):
        load_plugin(own, "method 'own'")
