"""Recording runs to Rerun (``.rrd``), with a blueprint, and reading them back."""

from .blueprint import default_blueprint
from .reader import read_columns
from .recorder import RerunRecorder, safe_set_outline

__all__ = ["RerunRecorder", "default_blueprint", "read_columns", "safe_set_outline"]
