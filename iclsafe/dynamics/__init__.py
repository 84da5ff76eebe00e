"""Plant forms as the controller knows them, and the constraint rows they give."""

from .body_inertia import BodyRegressor, body_parameters, set_body_parameters
from .dynamics import Dynamics
from .euler_lagrange import EulerLagrangeDynamics
from .euler_lagrange_rows import EulerLagrangeRowBuilder, discrete_target
from .regressor_form import RegressorDynamics, RegressorModel
from .regressor_rows import RegressorRowBuilder
from .rigid_body import PayloadSet, RigidBodyDynamics, payload_box, payload_only_box
from .rigid_body_rows import RigidBodyRowBuilder
from ..rows import BoundContext, ConstraintRows, RowBuilder, StepRows

__all__ = [
    "BodyRegressor",
    "BoundContext",
    "ConstraintRows",
    "Dynamics",
    "EulerLagrangeDynamics",
    "EulerLagrangeRowBuilder",
    "RegressorDynamics",
    "RegressorModel",
    "RegressorRowBuilder",
    "RigidBodyDynamics",
    "RigidBodyRowBuilder",
    "RowBuilder",
    "StepRows",
    "body_parameters",
    "discrete_target",
    "payload_box",
    "payload_only_box",
    "PayloadSet",
    "set_body_parameters",
]
