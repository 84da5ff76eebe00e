"""Nominal controllers and their references."""

from .computed_torque import ComputedTorque
from .controller import NominalController
from .reference import EllipticSpiral, Reference, ReferenceSample

__all__ = ["ComputedTorque", "EllipticSpiral", "NominalController", "Reference", "ReferenceSample"]
