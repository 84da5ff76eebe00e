"""Plant forms as the controller knows them, and the constraint rows they give."""

from .dynamics import Dynamics
from .euler_lagrange import EulerLagrangeDynamics
from .regressor_form import RegressorDynamics, RegressorModel
from .rows import ConstraintRows

__all__ = ["ConstraintRows", "Dynamics", "EulerLagrangeDynamics", "RegressorDynamics", "RegressorModel"]
