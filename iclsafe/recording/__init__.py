"""Recording runs to Rerun (``.rrd``), with a blueprint, and reading them back.

The names below are loaded on first use: ``rerun`` is imported only by a run that records (or reads a
recording back), not by every program that imports the package.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_WHERE = {
    "Drawing": "drawing",
    "MujocoGeometry": "mujoco_geometry",
    "RerunRecorder": "recorder", "barrier_surfaces": "recorder", "safe_set_outline": "recorder",
    "default_blueprint": "blueprint",
    "read_columns": "reader",
}

__all__ = ["Drawing", "MujocoGeometry", "RerunRecorder", "barrier_surfaces", "default_blueprint", "read_columns", "safe_set_outline"]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)


if TYPE_CHECKING:
    from .blueprint import default_blueprint
    from .drawing import Drawing
    from .mujoco_geometry import MujocoGeometry
    from .reader import read_columns
    from .recorder import RerunRecorder, barrier_surfaces, safe_set_outline
