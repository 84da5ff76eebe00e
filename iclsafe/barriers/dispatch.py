"""The row kernels' dispatch on a compiled barrier's ``kind``, over the registered barriers.

The compiled row kernels (:mod:`iclsafe.dynamics._rows_kernels`) hold every barrier of a set as a
``kind`` code and a parameter row, and call the barrier's own kernels through three functions:

- ``barrier_value(kind, params, y, k) -> h``,
- ``barrier_gradient(kind, params, y, k, g)`` (writes ``dh/dy`` into ``g``),
- ``derivative_bounds(kind, params, y, k, radius) -> (G1, G2, G3)``.

Numba compiles a call only to a function it knows when it compiles, so these are a chain of
``if kind == ...`` over the package's compiled barriers in :attr:`CompiledBarrier.registry`
(every one that ``iclsafe.barriers`` imports). The chain is ordinary checked-in source,
:mod:`iclsafe.barriers._kind_dispatch`, written by ``python -m iclsafe.barriers._dispatch_source``
from the registry: nothing is generated, written or imported from outside the package at run time
(a dispatch written at import into a temporary folder let another user plant the code that ran).
Importing this module checks that the checked-in dispatch is the registry's (the same kinds, each
calling its barrier's own kernels) and refuses, in one line, a stale one: a compiled barrier added
to the package without regenerating it would otherwise be evaluated by another barrier's formulas.

A :class:`CompiledBarrier` of the user's own, outside the package, is not in the dispatch (the
package's cached row kernels are compiled against the package's dispatch, which must not depend on
what a program defined before importing them): the rows evaluate it through its Python methods,
which call its own compiled kernels (:data:`KINDS` says which kinds are in).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from . import _kind_dispatch
from ._dispatch_source import GENERATED, dispatch_source, package_barriers
from .barrier import Barrier, CompiledBarrier

__all__ = ["KINDS", "barrier_gradient", "barrier_value", "derivative_bounds", "dispatch_source", "values_at"]

_ROLES = (("value", "value_kernel"), ("gradient", "gradient_kernel"), ("bounds", "bounds_kernel"))


def _check(registry: dict[int, type]) -> None:
    """Raise :class:`ConfigurationError` unless the checked-in dispatch calls exactly ``registry``'s kernels."""
    compiled = tuple(getattr(_kind_dispatch, "KINDS", ()))
    wrong = [
        f"{registry[kind].__name__}.{attribute}"
        for kind in compiled if kind in registry
        for role, attribute in _ROLES
        if getattr(_kind_dispatch, f"{role}_{kind}", None) is not getattr(registry[kind], attribute)
    ]
    if compiled != tuple(sorted(registry)) or wrong:
        detail = f"calls other kernels than {', '.join(wrong)}" if wrong else f"dispatches on kinds {list(compiled)}"
        raise ConfigurationError(
            f"{GENERATED} {detail} but the package's compiled barriers are kinds {sorted(registry)}: "
            "regenerate it with python -m iclsafe.barriers._dispatch_source"
        )


_check(package_barriers())
barrier_value = _kind_dispatch.barrier_value
barrier_gradient = _kind_dispatch.barrier_gradient
derivative_bounds = _kind_dispatch.derivative_bounds

KINDS: tuple[int, ...] = tuple(_kind_dispatch.KINDS)
"""The kinds compiled into the dispatch: the package's compiled barriers."""


@jit
def _values_along(kind, params, points, k):  # type: ignore[no-untyped-def]
    """``h`` of the compiled barrier ``kind`` with ``params`` at each row of ``points`` ``(n, k)``: ``(n,)``."""
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = barrier_value(kind, params, points[i], k)
    return out


def values_at(barrier: Barrier, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """``barrier.value(points)`` for many points ``(..., k)`` (shape ``points.shape[:-1]``): one compiled call for a
    barrier of the package's dispatch (:data:`KINDS`), where :meth:`CompiledBarrier.value` calls its kernel once per
    point from Python; any other barrier's own method."""
    if isinstance(barrier, CompiledBarrier) and type(barrier).kind in KINDS:
        points = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(points.reshape(-1, barrier.dim))
        params = np.ascontiguousarray(barrier.params, dtype=float)
        return _values_along(type(barrier).kind, params, flat, barrier.dim).reshape(points.shape[:-1])  # type: ignore[no-any-return]
    return barrier.value(points)
