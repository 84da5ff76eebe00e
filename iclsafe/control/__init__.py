"""Nominal controllers and their references."""

from .computed_torque import ComputedTorque
from .controller import NominalController, ReferenceTracking
from .first_order_tracking import FirstOrderTracking
from .reference import EllipticSpiral, JointSinusoids, Reference, ReferenceSample, TimeScaled
from .task_space import TaskSpaceComputedTorque

__all__ = ["ComputedTorque", "EllipticSpiral", "JointSinusoids", "FirstOrderTracking", "NominalController", "ReferenceTracking", "Reference", "ReferenceSample", "TaskSpaceComputedTorque", "TimeScaled"]
