"""QP back ends: the interface, the persistent PIQP fast path, qpsolvers, and the registry."""

from .persistent_piqp import PersistentPiqp
from .qp_backend import QPBackend
from .qpsolvers_backend import QpsolversBackend
from .registry import available_backends, make_backend, register_backend

__all__ = ["PersistentPiqp", "QPBackend", "QpsolversBackend", "available_backends", "make_backend", "register_backend"]
