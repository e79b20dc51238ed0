"""Optional parts of the package: which extra a plug-in needs, and one clear error when it is missing.

The core needs gtsam, numpy and scipy only. The rest comes in extras: ``manip`` (pinocchio, coal,
the Panda model), ``learn`` (torch), ``viz`` (Rerun, matplotlib), ``ray``, ``tamp`` (pyperplan), and
``all``. A plug-in names the extras it needs on its entry point (``gnn = "gnn.method:gnn_method
[learn]"``); one whose extra is not installed is not offered, and asking for it raises
`MissingExtraError`, whose message is the ``pip install`` line that adds it. A plug-in whose import
fails for another reason (a syntax error, an exception in its module) raises `PluginError`, naming it.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Sequence
from importlib.metadata import (
    Distribution,
    EntryPoint,
    PackageNotFoundError,
    distribution,
    entry_points,
)
from typing import Any

from gtsam_fnlp.errors import FnlpError

DIST = "gtsam-fnlp"
# a missing one is a bug, not an extra
OWN_PACKAGES = frozenset({"gtsam_fnlp", "manip_factors", "gnn", "slam_demo", "tamp"})
_EXTRA_MARKER = re.compile(r"""extra\s*==\s*['"]([^'"]+)['"]""")
_NAME = re.compile(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)")


class MissingExtraError(FnlpError, ImportError):
    """A part of the package needs an extra that is not installed; the message says what to install."""


class PluginError(FnlpError):
    """A plug-in's entry point fails to load for a reason other than a missing extra; the message names it."""


def install_hint(extras: Sequence[str]) -> str:
    """The pip command that installs `extras` of this package."""
    return f"pip install '{DIST}[{','.join(extras)}]'"


def missing_extra(what: str, extras: Sequence[str], cause: ImportError | None = None) -> MissingExtraError:
    """The error for `what` (e.g. "method 'gnn'") needing `extras`, with the import that failed if any."""
    extras = list(extras) or ["all"]
    noun = "extra" if len(extras) == 1 else "extras"
    because = f" ({cause})" if cause is not None else ""
    err = MissingExtraError(f"{what} needs the {', '.join(extras)} {noun}: {install_hint(extras)}{because}")
    err.name = getattr(cause, "name", None)
    return err


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def extra_requirements(dist: Distribution, extra: str) -> list[str]:
    """The distribution names `dist` requires for `extra`, from its metadata."""
    names = []
    for req in dist.requires or ():
        spec, _, marker = req.partition(";")
        m = _EXTRA_MARKER.search(marker)
        name = _NAME.match(spec)
        if m and name and _normalize(m.group(1)) == _normalize(extra):
            names.append(name.group(1))
    return names


def _installed(name: str) -> bool:
    try:
        distribution(name)
    except PackageNotFoundError:
        return False
    return True


def unmet_extras(ep: EntryPoint) -> list[str]:
    """The extras `ep` declares whose requirements are not all installed (read from metadata, nothing imported)."""
    dist = getattr(ep, "dist", None)
    if dist is None:
        return []
    return [e for e in ep.extras if not all(_installed(r) for r in extra_requirements(dist, e))]


def require(what: str, extras: Sequence[str], *modules: str) -> None:
    """Import `modules`, or raise `MissingExtraError` naming `extras` for `what` when one is not installed."""
    for module in modules:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as err:
            raise missing_extra(what, extras, err) from err


def plugins(group: str, available: bool = False) -> dict[str, EntryPoint]:
    """The entry points of `group` by name, sorted; with `available`, only those whose extras are installed.

    The one place that reads entry points: methods, reducers, builders, augmenters and subcommands all come here.
    """
    found = sorted(entry_points(group=group), key=lambda ep: ep.name)
    return {ep.name: ep for ep in found if not (available and unmet_extras(ep))}


def plugin(group: str, name: str, what: str) -> Any | None:
    """Entry point `name` of `group`, loaded (`load_plugin`, its errors named by `what`); None when none is `name`."""
    ep = plugins(group).get(name)
    return None if ep is None else load_plugin(ep, what)


def load_plugin(ep: EntryPoint, what: str) -> Any:
    """`ep.load()`; `MissingExtraError` naming its extras when they are missing or its import fails for want of
    one, `PluginError` naming the entry point and the error when its import fails otherwise."""
    unmet = unmet_extras(ep)
    if unmet:
        raise missing_extra(what, unmet)
    try:
        return ep.load()
    except ModuleNotFoundError as err:
        if (err.name or "").split(".")[0] not in OWN_PACKAGES:
            raise missing_extra(what, ep.extras, err) from err
        raise _broken(ep, err) from err
    except Exception as err:  # a plug-in's own bug: named, so that the caller can go on without it
        raise _broken(ep, err) from err


def _broken(ep: EntryPoint, err: Exception) -> PluginError:
    return PluginError(f"plug-in {ep.name!r} ({ep.value}) fails to load: {type(err).__name__}: {err}")
