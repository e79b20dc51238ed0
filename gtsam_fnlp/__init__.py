"""gtsam-fnlp: minimal infeasible subgraphs of factored nonlinear programs on GTSAM.

    from gtsam_fnlp import FactoredNLP, find_conflicts
    nlp = FactoredNLP.from_gtsam(graph, values)
    nlp.is_feasible()
    find_conflicts(nlp, method="quickxplain", max_conflicts=1)

A Python constraint enters the graph as `custom_factor(...)`, a `gtsam.CustomFactor` whose
error and Jacobians are shape-checked on every call.
"""

import re
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from gtsam_fnlp.conflicts import Conflict, ConflictList, ConflictStats
from gtsam_fnlp.errors import (
    BadArgumentError,
    FileFormatError,
    FnlpError,
    JacobianShapeError,
    MalformedGraphError,
    MethodNotApplicableError,
    UnknownMethodError,
)
from gtsam_fnlp.extras import MissingExtraError, PluginError
from gtsam_fnlp.factors import custom_factor
from gtsam_fnlp.io import load_nlp, save_nlp
from gtsam_fnlp.nlp import Constraint, FactoredNLP, Variable
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.registry import available_methods, find_conflicts, register_method
from gtsam_fnlp.solver import (
    ChiSquareCriterion,
    ExtractionPolicy,
    LMConfig,
    ResidualCriterion,
    RestartConfig,
    SolverConfig,
    SolveResult,
    VerifyConfig,
)
from gtsam_fnlp.verify import Verification, verify_conflict


def _version() -> str:
    """The installed distribution's version, else (a source tree run without installing) pyproject.toml's."""
    try:
        return version("gtsam-fnlp")
    except PackageNotFoundError:
        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        found = re.search(r'^version\s*=\s*"([^"]+)"', pyproject.read_text(), re.M) if pyproject.exists() else None
        return found.group(1) if found else "unknown"


__version__ = _version()

__all__ = [
    "BadArgumentError",
    "ChiSquareCriterion",
    "Conflict",
    "ConflictList",
    "ConflictStats",
    "Constraint",
    "ExtractionPolicy",
    "FactoredNLP",
    "FeasibilityOracle",
    "FileFormatError",
    "FnlpError",
    "JacobianShapeError",
    "LMConfig",
    "MalformedGraphError",
    "MethodNotApplicableError",
    "MissingExtraError",
    "PluginError",
    "ResidualCriterion",
    "RestartConfig",
    "SolveResult",
    "SolverConfig",
    "UnknownMethodError",
    "Variable",
    "Verification",
    "VerifyConfig",
    "__version__",
    "available_methods",
    "custom_factor",
    "find_conflicts",
    "load_nlp",
    "register_method",
    "save_nlp",
    "verify_conflict",
]
