"""Barrier function candidates, the coordinates they are written in, and class-K functions."""

from .barrier import Barrier, CompiledBarrier
from .barrier_set import BarrierSet
from .class_k import ClassK, Cubic, Linear
from .body_position import BodyPosition
from .capsule import KeepOutCapsule
from .coordinates import Coordinates, PointOnChain
from .disk import KeepOutDisk
from .function import FunctionBarrier
from .half_plane import HalfPlane
from .joint_limits import joint_limit_barriers
from .joint_positions import JointPositions
from .joint_speeds import JointSpeedLimit, joint_speed_barriers
from .parabola import Parabola
from .site_position import SitePosition

__all__ = [
    "Barrier",
    "BodyPosition",
    "BarrierSet",
    "ClassK",
    "CompiledBarrier",
    "Coordinates",
    "Cubic",
    "FunctionBarrier",
    "HalfPlane",
    "JointPositions",
    "JointSpeedLimit",
    "KeepOutCapsule",
    "KeepOutDisk",
    "Linear",
    "Parabola",
    "PointOnChain",
    "SitePosition",
    "joint_limit_barriers",
    "joint_speed_barriers",
]
