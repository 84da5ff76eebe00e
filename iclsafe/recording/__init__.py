"""Recording runs to Rerun (``.rrd``), with a blueprint, and reading them back."""

from .blueprint import default_blueprint
from .drawing import Drawing
from .reader import read_columns
from .mujoco_geometry import MujocoGeometry
from .recorder import RerunRecorder, barrier_surfaces, safe_set_outline

__all__ = ["Drawing", "MujocoGeometry", "RerunRecorder", "barrier_surfaces", "default_blueprint", "read_columns", "safe_set_outline"]
