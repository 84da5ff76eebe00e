"""Back ends by name, as qpsolvers' ``solve_function``: ``piqp`` and every qpsolvers solver, plus yours."""

from __future__ import annotations

from collections.abc import Callable

from ...exceptions import ConfigurationError
from .persistent_piqp import PersistentPiqp
from .projection import ProjectionQP
from .qp_backend import QPBackend
from .qpsolvers_backend import QpsolversBackend

_REGISTRY: dict[str, Callable[[], QPBackend]] = {"projection": ProjectionQP, "piqp": PersistentPiqp}

DEFAULT_SOLVER = "projection"
"""The back end every filter, scenario, campaign and command uses unless told otherwise: the compiled exact
projection (:class:`ProjectionQP`); ``"piqp"`` is the persistent interior-point solver."""


def register_backend(name: str, factory: Callable[[], QPBackend]) -> None:
    """Make ``SafetyFilter(..., solver=name)`` use ``factory()`` (a :class:`QPBackend` class or a function)."""
    if not isinstance(name, str) or not name or ":" in name:
        raise ConfigurationError(f"a back end's name must be a non-empty string without ':', got {name!r}")
    if not callable(factory):
        raise ConfigurationError(f"register_backend({name!r}, ...) needs a callable that returns a QPBackend, got {factory!r}")
    _REGISTRY[name] = factory


def available_backends() -> list[str]:
    """Every name :func:`make_backend` accepts (the one list of solver names): the registered ones (the default,
    ``projection``, first), then each installed qpsolvers solver, by its name and as ``qpsolvers:NAME``."""
    import qpsolvers

    installed = sorted(qpsolvers.available_solvers)
    names = [*_REGISTRY, *(s for s in installed if s not in _REGISTRY), *(f"qpsolvers:{s}" for s in installed)]
    return list(dict.fromkeys(names))


def make_backend(solver: str | QPBackend) -> QPBackend:
    """A back end from a name (or the instance itself).

    ``"projection"`` (the default) is the compiled exact solver, ``"piqp"`` the persistent PIQP solver; a name registered with :func:`register_backend`
    gives that; any other name goes through qpsolvers (``"qpsolvers:piqp"`` forces the
    qpsolvers route for PIQP, to compare the two).

    Raises:
        ConfigurationError: Unknown name (the message lists the valid ones) or not a back end.
    """
    if isinstance(solver, QPBackend):
        return solver
    if not isinstance(solver, str):
        raise ConfigurationError(f"solver must be a name or a QPBackend, got {solver!r}; names: {available_backends()}")
    if solver in _REGISTRY:
        backend = _REGISTRY[solver]()
        if not isinstance(backend, QPBackend):
            raise ConfigurationError(f"the back end registered as {solver!r} returned {backend!r}, not a QPBackend")
        return backend
    import qpsolvers

    name = solver.removeprefix("qpsolvers:")
    if name not in qpsolvers.available_solvers:
        raise ConfigurationError(f"QP solver {solver!r} is neither registered nor an installed qpsolvers solver; valid: {available_backends()}")
    return QpsolversBackend(name)
