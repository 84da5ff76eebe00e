"""Barriers written in Python, evaluated from compiled code: a :class:`~iclsafe.barriers.FunctionBarrier`, or any
:class:`~iclsafe.barriers.Barrier` of the user's own without compiled formulas.

The compiled row kernels hold each barrier of a set as a ``kind`` and a row of parameters
(:mod:`iclsafe.barriers.dispatch`). A barrier with no compiled formulas has the kind :data:`PYTHON` and its row's first
entry is its handle here (:func:`register`). For those rows the kernels call

- :func:`python_value` ``(params, y, k) -> h``,
- :func:`python_values` ``(params, y, y_back, k) -> (h(y), h(y_back))`` (a step's two points, in one call),
- :func:`python_linearisation` ``(params, y, k, g) -> h`` (writes ``dh/dy`` into ``g``),
- :func:`python_bounds` ``(params, y, k, radius) -> (G1, G2, G3)``,
- :func:`python_rows` ``(params, y, k, radius, g) -> (h, G1, G2)``: the last two in one call (what a row at an
  input needs with unknown parameters).

Each is a plain Python function (what runs under ``NUMBA_DISABLE_JIT=1``) with a Numba overload that writes ``y``
into the barrier's region of :data:`IO` and calls one C function, ``iclsafe_python_barrier(handle, what, k,
radius)``, by its symbol name: a ``ctypes`` callback into this module, registered with LLVM under that name when
this module is imported (before any cached kernel is loaded), as :data:`IO` is under its own. Both are found by
name, not by an address in the machine code, so the kernels stay cacheable on disk, as MuJoCo's functions do
(:mod:`iclsafe.mujoco_calls`). The callback looks the barrier up, calls its methods on a copy of ``y`` and writes
the numbers into the region after ``y``: the calls the rows' Python path made, at about 0.3 us per call beside the
methods' own time. So a set with a barrier of the
user's own keeps the whole step compiled (and a run keeps its compiled chunks), with Python entered only for that
barrier.

**Errors.** An exception cannot cross compiled code. The callback keeps the first one, writes NaN into the outputs
(the rows are then not finite, and no step is taken on them) and returns; the Python code that called the compiled
code calls :func:`raise_pending` at once, which raises it with the barrier's traceback, as a call from Python would.
The callback runs on the thread that called the compiled code, which holds the GIL (no kernel here releases it).

**Lifetime.** :func:`register` keeps the barrier until its ``owner`` (the table whose rows hold the handle) is
collected.
"""

from __future__ import annotations

import ctypes
import math
import weakref
from typing import TYPE_CHECKING, Any

import llvmlite.binding as llvm
import numpy as np
from llvmlite import ir
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic, overload

from .._jit import jit
from ..exceptions import ConfigurationError

if TYPE_CHECKING:
    from .barrier import Barrier

PYTHON = -1
"""The ``kind`` of a row whose barrier is evaluated by its Python methods through this module."""

VALUE, LINEARISE, BOUNDS, ROWS, VALUES = 0, 1, 2, 3, 4
"""What the callback is asked for (``what``): ``h``; ``h`` and ``dh/dy``; ``G1, G2, G3``; ``h``, ``dh/dy`` and
``G1, G2, G3``; ``h`` at ``y`` and at a second point (``IO[k:2k]``), written after both points."""

SYMBOL = "iclsafe_python_barrier"
"""The C name compiled code calls: ``int32 iclsafe_python_barrier(int64 handle, int64 what, int64 k, double radius)``."""

IO_SYMBOL = "iclsafe_python_barrier_io"
"""The C name of :data:`IO`, where the numbers cross: a barrier's region of it (its handle's) holds ``y`` in its first
``k`` entries, written by compiled code before the call, and the result after them, written by the callback
(``h``; ``h, dh/dy``; ``G1, G2, G3``; ``h, dh/dy, G1, G2, G3``; for two points the second point, then both values)."""

MAX_DIM = 64
"""The largest barrier dimension ``k`` a region holds."""

REGION = 2 * MAX_DIM + 4
"""Numbers per region."""

REGIONS = 4096
"""Regions, one per registered barrier alive: a loop runs on one thread, and two loops on two threads hold
different barrier tables, so a call on one thread never reads what a call on another wrote (the GIL can pass
between threads while a barrier's method runs)."""

IO_SIZE = REGION * REGIONS
IO = np.zeros(IO_SIZE)
"""Every region (its pages are committed as they are used)."""

_BARRIERS: list[Any] = [None] * REGIONS  # by handle (its region)
_PARTS: list[Any] = [None] * REGIONS  # by handle: its region's y, second point and gradient views and a memoryview
_FREE = list(range(REGIONS - 1, -1, -1))
_VIEWS = [IO[r * REGION : (r + 1) * REGION] for r in range(REGIONS)]
_PENDING: list[BaseException] = []
_FLOAT = np.dtype(np.float64)


def register(barrier: "Barrier", owner: object) -> int:
    """A handle for ``barrier`` (its region of :data:`IO`, an integer exact as a float in a parameter row), kept until
    ``owner`` is collected.

    Raises:
        ConfigurationError: The barrier's dimension is above :data:`MAX_DIM`, or :data:`REGIONS` are in use.
    """
    if not 1 <= int(barrier.dim) <= MAX_DIM:
        raise ConfigurationError(f"barrier {barrier.name!r} has dimension {barrier.dim}; the rows take 1 to {MAX_DIM}")
    if not _FREE:
        raise ConfigurationError(f"{REGIONS} barriers of your own are in use by live row builders; drop some first")
    handle = _FREE.pop()
    k, region = int(barrier.dim), _VIEWS[handle]
    _BARRIERS[handle] = barrier
    _PARTS[handle] = (region[:k], region[k : 2 * k], region[k + 1 : 2 * k + 1], region.data)  # (made once: a view costs)
    weakref.finalize(owner, _release, handle)
    return handle


def _release(handle: int) -> None:
    _BARRIERS[handle] = _PARTS[handle] = None
    _FREE.append(handle)


def raise_pending() -> None:
    """Raise the exception a barrier's method raised inside compiled code since the last call, if any (the first
    one; any later ones are dropped with it)."""
    if _PENDING:
        error = _PENDING[0]
        _PENDING.clear()
        raise error


def _python_side(handle: int, what: int, k: int, radius: float) -> int:
    """The C callback: the barrier's methods for ``what`` at ``y`` (a copy of its region's first ``k`` numbers), the
    results written after them once every method has returned; 0, or 1 after keeping the method's exception (the
    outputs NaN)."""
    region = _VIEWS[handle]
    try:
        barrier = _BARRIERS[handle]
        y_view, back_view, gradient_view, out = _PARTS[handle]  # (out: a memoryview, where a number costs least)
        if y_view.size != k:
            raise ConfigurationError(f"barrier {getattr(barrier, 'name', '?')!r} is called with {k} coordinates; it has dimension {y_view.size}")
        y = y_view.copy()
        if what == VALUES:
            y_back = back_view.copy()
            h, h_back = float(barrier.value(y)), float(barrier.value(y_back))
            out[2 * k], out[2 * k + 1] = h, h_back
            return 0
        if what == BOUNDS:
            g1, g2, g3 = barrier.derivative_bounds(y, radius)
            out[k], out[k + 1], out[k + 2] = float(g1), float(g2), float(g3)
            return 0
        h = float(barrier.value(y))
        if what == VALUE:
            out[k] = h
            return 0
        g = barrier.gradient(y)
        if type(g) is not np.ndarray or g.dtype is not _FLOAT:
            g = np.asarray(g, dtype=float)
        if g.shape != y.shape:
            raise ConfigurationError(f"barrier {getattr(barrier, 'name', '?')!r}: gradient returned shape {g.shape}, expected ({k},)")
        if what == ROWS:
            g1, g2, g3 = barrier.derivative_bounds(y, radius)
            out[2 * k + 1], out[2 * k + 2], out[2 * k + 3] = float(g1), float(g2), float(g3)
        gradient_view[:] = g
        out[k] = h
        return 0
    except BaseException as error:  # (a KeyboardInterrupt too: raise_pending raises it again)
        region[2 * k if what == VALUES else k : 2 * k + 4] = math.nan  # (every output; VALUES' come after its second point)
        if not _PENDING:
            _PENDING.append(error)
        return 1


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64, ctypes.c_double)
_C_SIDE = _CALLBACK(_python_side)  # (kept alive: LLVM holds only its address)
llvm.add_symbol(SYMBOL, ctypes.cast(_C_SIDE, ctypes.c_void_p).value)
llvm.add_symbol(IO_SYMBOL, IO.ctypes.data)


@intrinsic
def _c_python_barrier(typingctx, handle, what, k, radius):  # type: ignore[no-untyped-def]
    """``int32 iclsafe_python_barrier(int64 handle, int64 what, int64 k, double radius)``."""

    def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.IntType(32), [i64, i64, i64, ir.DoubleType()])
        function = cgutils.get_or_insert_function(builder.module, fnty, SYMBOL)
        return builder.call(function, llargs)

    return types.int32(types.int64, types.int64, types.int64, types.float64), codegen


@intrinsic
def _c_io(typingctx):  # type: ignore[no-untyped-def]
    """A pointer to the first number of :data:`IO` (the external ``double iclsafe_python_barrier_io[]``)."""

    def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
        module = builder.module
        exchange = module.globals.get(IO_SYMBOL)
        if exchange is None:
            exchange = ir.GlobalVariable(module, ir.ArrayType(ir.DoubleType(), IO.size), IO_SYMBOL)
            exchange.linkage = "external"
        return builder.bitcast(exchange, ir.DoubleType().as_pointer())

    return types.CPointer(types.float64)(), codegen


# ------------------------------------------------------------- the functions
def _call(params: np.ndarray, y: np.ndarray, k: int, what: int, radius: float) -> np.ndarray:
    """The Python path's call: ``y`` into the barrier's region, the callback, and the region's numbers after ``y``."""
    region = _VIEWS[int(params[0])]
    region[:k] = y[:k]
    _python_side(int(params[0]), what, k, radius)
    return region[k:]


def python_value(params: np.ndarray, y: np.ndarray, k: int) -> float:
    """``h(y)`` of the barrier whose handle is ``params[0]`` (NaN after an exception: :func:`raise_pending`)."""
    return float(_call(params, y, k, VALUE, 0.0)[0])


def python_values(params: np.ndarray, y: np.ndarray, y_back: np.ndarray, k: int) -> tuple[float, float]:
    """``(h(y), h(y_back))`` of the barrier whose handle is ``params[0]``, in one call."""
    _VIEWS[int(params[0])][k : 2 * k] = y_back[:k]
    out = _call(params, y, k, VALUES, 0.0)
    return float(out[k]), float(out[k + 1])


def python_linearisation(params: np.ndarray, y: np.ndarray, k: int, g: np.ndarray) -> float:
    """``h(y)``, with ``dh/dy`` at ``y`` written into ``g`` ``(k,)``, of the barrier whose handle is ``params[0]``."""
    out = _call(params, y, k, LINEARISE, 0.0)
    g[:k] = out[1 : k + 1]
    return float(out[0])


def python_bounds(params: np.ndarray, y: np.ndarray, k: int, radius: float) -> tuple[float, float, float]:
    """``(G1, G2, G3)`` over the ball of ``radius`` around ``y`` (:meth:`Barrier.derivative_bounds`), of the barrier
    whose handle is ``params[0]``."""
    out = _call(params, y, k, BOUNDS, float(radius))
    return float(out[0]), float(out[1]), float(out[2])


def python_rows(params: np.ndarray, y: np.ndarray, k: int, radius: float, g: np.ndarray) -> tuple[float, float, float]:
    """``(h, G1, G2)`` at ``y``, with ``dh/dy`` written into ``g`` (:func:`python_linearisation` and
    :func:`python_bounds` in one call), of the barrier whose handle is ``params[0]``."""
    out = _call(params, y, k, ROWS, float(radius))
    g[:k] = out[1 : k + 1]
    return float(out[0]), float(out[k + 1]), float(out[k + 2])


@jit
def _region(params):  # type: ignore[no-untyped-def]
    """The region of :data:`IO` of the barrier whose handle is ``params[0]``, as an array (no allocation, no
    reference count)."""
    handle = int(params[0])
    return carray(_c_io(), (IO_SIZE,))[handle * REGION : (handle + 1) * REGION]


@jit
def _exchange(params, y, k, what, radius):  # type: ignore[no-untyped-def]
    """Compiled :func:`_call`: ``y`` into the region, the callback, and the region (its numbers after ``y``)."""
    region = _region(params)
    for j in range(k):
        region[j] = y[j]
    _c_python_barrier(int(params[0]), what, k, radius)
    return region


@overload(python_value)
def _python_value(params, y, k):  # type: ignore[no-untyped-def]
    return lambda params, y, k: _exchange(params, y, k, VALUE, 0.0)[k]


@overload(python_linearisation)
def _python_linearisation(params, y, k, g):  # type: ignore[no-untyped-def]
    def implementation(params, y, k, g):  # type: ignore[no-untyped-def]
        io = _exchange(params, y, k, LINEARISE, 0.0)
        for j in range(k):
            g[j] = io[k + 1 + j]
        return io[k]

    return implementation


@overload(python_bounds)
def _python_bounds(params, y, k, radius):  # type: ignore[no-untyped-def]
    def implementation(params, y, k, radius):  # type: ignore[no-untyped-def]
        io = _exchange(params, y, k, BOUNDS, radius)
        return io[k], io[k + 1], io[k + 2]

    return implementation


@overload(python_rows)
def _python_rows(params, y, k, radius, g):  # type: ignore[no-untyped-def]
    def implementation(params, y, k, radius, g):  # type: ignore[no-untyped-def]
        io = _exchange(params, y, k, ROWS, radius)
        for j in range(k):
            g[j] = io[k + 1 + j]
        return io[k], io[2 * k + 1], io[2 * k + 2]

    return implementation


@overload(python_values)
def _python_values(params, y, y_back, k):  # type: ignore[no-untyped-def]
    def implementation(params, y, y_back, k):  # type: ignore[no-untyped-def]
        region = _region(params)
        for j in range(k):
            region[k + j] = y_back[j]
        region = _exchange(params, y, k, VALUES, 0.0)
        return region[2 * k], region[2 * k + 1]

    return implementation
