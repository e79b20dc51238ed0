"""Errors of the learning layer; each is a `FnlpError`, so the CLI prints it as one line."""

from gtsam_fnlp.errors import FileFormatError


class ModelMismatchError(FileFormatError):
    """A model (or checkpoint) meets data it cannot read: an unknown constraint kind, another feature width."""
