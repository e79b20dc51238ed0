"""Errors raised on bad input; each message names the problem."""


class FnlpError(ValueError):
    """Base class of every error this package raises on bad input."""


class MalformedGraphError(FnlpError):
    """The factor graph or its values cannot form a Factored-NLP."""


class UnknownMethodError(FnlpError):
    """`find_conflicts` was asked for a method no one registered."""


class JacobianShapeError(FnlpError):
    """A custom factor returned an error or Jacobian of the wrong shape."""


class FileFormatError(FnlpError):
    """A saved Factored-NLP (or dataset file) is corrupt or of another format version."""


class UnsettledConflictError(FnlpError):
    """LM calls a set infeasible, yet every minimal conflict reduced from it was then solved feasible."""


class SolveBudgetError(FnlpError):
    """A `FeasibilityOracle` was asked for one more solve than its `max_solves` allows."""


class BadArgumentError(FnlpError):
    """An argument is of the wrong type or outside its range; the message names it and the range."""


class MethodNotApplicableError(FnlpError):
    """A conflict method cannot run on this NLP (it reads what this NLP lacks); the message says what it needs."""
