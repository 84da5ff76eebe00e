"""The compiled side of the row contract: three entry points that compiled code calls, and a registry a dynamics form
fills with its kernels.

The safety filter's one-call step (:func:`~iclsafe.filter._step_kernel.whole_step`) needs, inside compiled code, a
step's rows before the input and then at every input it tries. It calls them through this module only, so it depends
on the contract and not on any dynamics form:

- :func:`prepare_rows` ``(prepare, theta_ref, deviation, deviation_norm, theta_lower) -> (h, psi, target, y, at)``: the
  step before the input (shapes ``(d,)``, ``(d,)``, ``(d,)``, ``(sum k,)``), for the context's reference parameters,
  per-parameter deviation, bound on the deviation's norm and lower bounds (the fields of
  :class:`~iclsafe.rows.BoundContext`: ``(p,)``, ``(p,)``, a float, ``(p,)``); ``at`` is what :func:`rows_at` needs
  after it;
- :func:`rows_at` ``(u, at) -> RowArrays``: the rows at the input ``u`` ``(m,)`` (:class:`RowArrays`);
- :func:`rows_usable` ``(prepare, theta_lower) -> bool``: whether the form's parameter layout allows rows for a
  context whose parameters are at least ``theta_lower`` (e.g. the Euler-Lagrange form needs its inertia scale to keep
  a positive lower bound).

``prepare`` is whatever :meth:`~iclsafe.rows.RowBuilder.step_arguments` returns: a ``NamedTuple`` whose class tells the
form apart. A form registers its kernels for its classes once, at import (:func:`register_compiled_rows`); compiled
callers are then specialised on the class at compile time (a Numba overload per entry point), and a call from Python
(or with ``NUMBA_DISABLE_JIT=1``) looks the class up in the same registry.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numba.extending import overload


class RowArrays(NamedTuple):
    """One step's rows at one input ``u``, as compiled code makes and reads them (the array part of
    :class:`~iclsafe.rows.ConstraintRows`, whose docstring says what each is): ``a`` ``(d, m)``, ``phi`` ``(d, p)``,
    ``c`` ``(d,)`` (``remainder`` included), ``remainder`` ``(d,)``, ``psi_next`` ``(d,)``, and the slopes in ``u``
    ``phi_u`` ``(d, p, m)`` and ``c_u`` ``(d, m)``."""

    a: np.ndarray
    phi: np.ndarray
    c: np.ndarray
    remainder: np.ndarray
    psi_next: np.ndarray
    phi_u: np.ndarray
    c_u: np.ndarray


class CompiledRows(NamedTuple):
    """One form's kernels for one kind of ``prepare`` structure (:func:`register_compiled_rows`)."""

    prepare: Callable[..., Any]
    rows_at: Callable[..., Any]
    usable: Callable[..., Any]


_BY_PREPARE: dict[type, CompiledRows] = {}
_BY_AT: dict[type, CompiledRows] = {}


def register_compiled_rows(
    prepare_class: type, at_class: type, prepare: Callable[..., Any], rows_at: Callable[..., Any], usable: Callable[..., Any],
) -> None:
    """Register a form's compiled kernels (Numba dispatchers) for its ``prepare`` structure's class and the ``at``
    structure's class its ``prepare`` kernel returns.

    Raises:
        ValueError: A class is registered already with other kernels.
    """
    kernels = CompiledRows(prepare, rows_at, usable)
    for table, cls in ((_BY_PREPARE, prepare_class), (_BY_AT, at_class)):
        if table.get(cls, kernels) != kernels:
            raise ValueError(f"{cls.__qualname__} has compiled rows registered already")
    _BY_PREPARE[prepare_class] = _BY_AT[at_class] = kernels


def _kernels(table: dict[type, CompiledRows], cls: type) -> CompiledRows:
    try:
        return table[cls]
    except KeyError:
        known = ", ".join(sorted(c.__qualname__ for c in table)) or "none"
        raise TypeError(f"no compiled rows are registered for {cls.__qualname__} (registered: {known})") from None


def prepare_rows(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """The step's rows before the input, by the registered form of ``prepare`` (module docstring)."""
    return _kernels(_BY_PREPARE, type(prepare)).prepare(prepare, theta_ref, deviation, deviation_norm, theta_lower)


def rows_at(u, at):  # type: ignore[no-untyped-def]
    """The rows at the input ``u``, by the registered form of ``at`` (module docstring)."""
    return _kernels(_BY_AT, type(at)).rows_at(u, at)


def rows_usable(prepare, theta_lower):  # type: ignore[no-untyped-def]
    """Whether the registered form of ``prepare`` allows rows for parameters at least ``theta_lower`` (module
    docstring)."""
    return _kernels(_BY_PREPARE, type(prepare)).usable(prepare, theta_lower)


def _registered(table: dict[type, CompiledRows], numba_type: Any) -> CompiledRows:
    """The kernels for a named tuple's Numba type (its ``instance_class``), at compile time."""
    cls = getattr(numba_type, "instance_class", None)
    if cls is None:
        raise TypeError(f"compiled rows take a registered NamedTuple, got the Numba type {numba_type}")
    return _kernels(table, cls)


@overload(prepare_rows, inline="always")
def _prepare_rows(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    kernel = _registered(_BY_PREPARE, prepare).prepare
    return lambda prepare, theta_ref, deviation, deviation_norm, theta_lower: kernel(prepare, theta_ref, deviation, deviation_norm,
                                                                                     theta_lower)


@overload(rows_at, inline="always")
def _rows_at(u, at):  # type: ignore[no-untyped-def]
    kernel = _registered(_BY_AT, at).rows_at
    return lambda u, at: kernel(u, at)


@overload(rows_usable, inline="always")
def _rows_usable(prepare, theta_lower):  # type: ignore[no-untyped-def]
    kernel = _registered(_BY_PREPARE, prepare).usable
    return lambda prepare, theta_lower: kernel(prepare, theta_lower)
