"""The safety filter: the QP of eq. 20, its bounds (eq. 13, 17), solvers, the check of each answer, and infeasibility handling."""

from .backends import DEFAULT_SOLVER, PersistentPiqp, ProjectionQP, QPBackend, QpsolversBackend, available_backends, make_backend, register_backend
from .problem import FilterResult, SafetyProblem
from .safety_filter import SafetyFilter, least_violation_input
from .tuning import FilterTuning
from .uncertainty import Mode, icl_bound, oracle_bound, parameter_context, robust_bound

__all__ = [
    "DEFAULT_SOLVER",
    "FilterResult",
    "FilterTuning",
    "Mode",
    "PersistentPiqp",
    "ProjectionQP",
    "QPBackend",
    "QpsolversBackend",
    "SafetyFilter",
    "SafetyProblem",
    "available_backends",
    "icl_bound",
    "least_violation_input",
    "make_backend",
    "oracle_bound",
    "parameter_context",
    "register_backend",
    "robust_bound",
]
