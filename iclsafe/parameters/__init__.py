"""Parameter sets ``Theta`` (Assumption 1): support functions and norm bounds."""

from .ball import Ball
from .box import Box
from .parameter_set import ParameterSet

__all__ = ["Ball", "Box", "ParameterSet"]
