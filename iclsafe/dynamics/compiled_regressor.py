"""Compiled regressors ``Y(x, t)`` of the paper form, for runs whose steps are compiled chunks.

A :class:`~iclsafe.dynamics.RegressorModel`'s ``regressor`` is a Python function, which compiled code cannot call
cheaply. A model may also name a compiled form of it (``RegressorModel(..., compiled=...)``): an instance of a
``NamedTuple`` class (its fields are the regressor's own constants, if any) for which a Numba kernel
``kernel(form, x, t, Y)`` is registered here, writing ``Y(x, t)`` ``(n, p)`` into ``Y`` for the state ``x`` ``(n,)``
at the time ``t`` [s]. Compiled callers reach the kernel through :func:`regressor_into`, which is specialised on the
form's class at compile time (a Numba overload, as :mod:`iclsafe.rows.compiled` does for the rows), so the chunk that
calls it stays cached on disk; a call from Python looks the class up in the same registry.

The model's Python ``regressor`` should call the same kernel (as the paper example's does): then the per-step path
and the compiled chunks compute the same ``Y`` to the bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba.extending import overload

_KERNELS: dict[type, Callable[..., Any]] = {}


def register_regressor(form_class: type, kernel: Callable[..., Any]) -> None:
    """Register ``kernel(form, x, t, Y)`` (a Numba dispatcher) for the ``NamedTuple`` class ``form_class``.

    Raises:
        ValueError: The class is registered already with another kernel.
    """
    if _KERNELS.get(form_class, kernel) is not kernel:
        raise ValueError(f"{form_class.__qualname__} has a compiled regressor registered already")
    _KERNELS[form_class] = kernel


def registered(form: object) -> bool:
    """Whether ``form``'s class has a compiled regressor registered."""
    return type(form) in _KERNELS


def _kernel(cls: type) -> Callable[..., Any]:
    try:
        return _KERNELS[cls]
    except KeyError:
        known = ", ".join(sorted(c.__qualname__ for c in _KERNELS)) or "none"
        raise TypeError(f"no compiled regressor is registered for {cls.__qualname__} (registered: {known})") from None


def regressor_into(form, x, t, Y):  # type: ignore[no-untyped-def]
    """``Y(x, t)`` into ``Y`` by the kernel registered for ``form``'s class (module docstring)."""
    _kernel(type(form))(form, x, t, Y)


@overload(regressor_into)
def _regressor_into(form, x, t, Y):  # type: ignore[no-untyped-def]
    cls = getattr(form, "instance_class", None)
    if cls is None:
        raise TypeError(f"a compiled regressor is a registered NamedTuple, got the Numba type {form}")
    kernel = _kernel(cls)
    return lambda form, x, t, Y: kernel(form, x, t, Y)
