"""The safety filter: the QP of eq. 20, its bounds (eq. 13, 17), solvers and infeasibility handling."""

from .backends import PersistentPiqp, QPBackend, QpsolversBackend, make_backend
from .problem import FilterResult, SafetyProblem
from .safety_filter import SafetyFilter
from .uncertainty import Mode, icl_bound, oracle_bound, robust_bound

__all__ = [
    "FilterResult",
    "Mode",
    "PersistentPiqp",
    "QPBackend",
    "QpsolversBackend",
    "SafetyFilter",
    "SafetyProblem",
    "icl_bound",
    "make_backend",
    "oracle_bound",
    "robust_bound",
]
