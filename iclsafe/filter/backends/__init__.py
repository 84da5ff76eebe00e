"""QP back ends: the interface, the persistent PIQP fast path, qpsolvers, and the registry."""

from .persistent_piqp import PersistentPiqp
from .projection import ProjectionQP
from .qp_backend import QPBackend
from .qpsolvers_backend import QpsolversBackend
from .registry import DEFAULT_SOLVER, available_backends, make_backend, register_backend

__all__ = ["DEFAULT_SOLVER", "PersistentPiqp", "ProjectionQP", "QPBackend", "QpsolversBackend", "available_backends", "make_backend", "register_backend"]
