"""General conflict extractors: reducers to one minimal conflict, and enumeration of several."""

from gtsam_fnlp.extract.deletion import deletion_filter
from gtsam_fnlp.extract.enumerate import enumerate_conflicts
from gtsam_fnlp.extract.quickxplain import quickxplain

__all__ = ["deletion_filter", "enumerate_conflicts", "quickxplain"]
