"""gtsam-fnlp: minimal infeasible subgraphs of factored nonlinear programs on GTSAM.

    from gtsam_fnlp import FactoredNLP, find_conflicts
    nlp = FactoredNLP.from_gtsam(graph, values)
    nlp.is_feasible()
    find_conflicts(nlp, method="quickxplain", max_conflicts=1)
"""

from gtsam_fnlp.conflicts import Conflict, ConflictList, ConflictStats
from gtsam_fnlp.errors import (
    FileFormatError,
    FnlpError,
    JacobianShapeError,
    MalformedGraphError,
    UnknownMethodError,
)
from gtsam_fnlp.nlp import Constraint, FactoredNLP, Variable
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.registry import available_methods, find_conflicts, register_method
from gtsam_fnlp.solver import ChiSquareCriterion, ResidualCriterion, SolveResult, SolverConfig
from gtsam_fnlp.verify import Verification, verify_conflict

__all__ = [
    "ChiSquareCriterion",
    "Conflict",
    "ConflictList",
    "ConflictStats",
    "Constraint",
    "FactoredNLP",
    "FeasibilityOracle",
    "FileFormatError",
    "FnlpError",
    "JacobianShapeError",
    "MalformedGraphError",
    "ResidualCriterion",
    "SolveResult",
    "SolverConfig",
    "UnknownMethodError",
    "Variable",
    "Verification",
    "available_methods",
    "find_conflicts",
    "register_method",
    "verify_conflict",
]
