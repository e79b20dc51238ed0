"""Print the constraints file of the tested set: every distribution `gtsam-fnlp[all,dev]` pulls in, at the
version installed in this environment (`make constraints` writes it to constraints.txt)."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, distribution

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = "gtsam-fnlp"


def requirements(name: str, extras: frozenset[str]) -> list[Requirement]:
    """What distribution `name` requires here with `extras` (environment markers read as pip reads them)."""
    reqs = [Requirement(r) for r in distribution(name).requires or ()]
    return [r for r in reqs if r.marker is None or any(r.marker.evaluate({"extra": e}) for e in extras or {""})]


def closure(root: str = ROOT, extras: frozenset[str] = frozenset({"all", "dev"})) -> dict[str, str]:
    """The installed version of every distribution `root[extras]` reaches, by canonical name, `root` left out."""
    seen: dict[str, frozenset[str]] = {}
    todo = [(canonicalize_name(root), extras)]
    while todo:
        key, wanted = todo.pop()
        if key in seen and wanted <= seen[key]:
            continue
        seen[key] = seen.get(key, frozenset()) | wanted
        try:
            todo.extend((canonicalize_name(r.name), frozenset(r.extras)) for r in requirements(key, seen[key]))
        except PackageNotFoundError:
            sys.exit(f"{key} is required but not installed here; install '.[all,dev]' first")
    seen.pop(canonicalize_name(root))
    return {key: distribution(key).version.split("+")[0] for key in sorted(seen)}  # a local label (+cpu): any build


def main() -> None:
    print("# The tested set: every dependency of gtsam-fnlp[all,dev] at the version the tests passed on.")
    print("# `make` installs with `-c constraints.txt`; regenerate with `make constraints` after an upgrade.")
    for key, version in closure().items():
        print(f"{key}=={version}")


if __name__ == "__main__":
    main()
