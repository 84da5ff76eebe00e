"""Barrier function candidates, the coordinates they are written in, and class-K functions."""

from .barrier import Barrier
from .barrier_set import BarrierSet
from .class_k import ClassK, Cubic, Linear
from .coordinates import Coordinates, JointPositions, SitePosition
from .disk import KeepOutDisk
from .function import FunctionBarrier
from .half_plane import HalfPlane
from .joint_limits import joint_limit_barriers
from .parabola import Parabola

__all__ = [
    "Barrier",
    "BarrierSet",
    "ClassK",
    "Coordinates",
    "Cubic",
    "FunctionBarrier",
    "HalfPlane",
    "JointPositions",
    "KeepOutDisk",
    "Linear",
    "Parabola",
    "SitePosition",
    "joint_limit_barriers",
]
