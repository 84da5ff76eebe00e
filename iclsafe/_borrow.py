"""``borrow``: the arrays of a structure handed to compiled code, as views that carry no reference count.

Every array Numba holds has a *meminfo*, the record that owns its memory, and Numba counts references on it: an
``NRT_incref`` when an array is passed, unpacked from a tuple, sliced or bound to a variable, an ``NRT_decref`` when
that name dies. Each count is an out-of-line call with an atomic add (the arrays may be shared between threads), and
LLVM's reference-count pruning removes the pairs only in simple functions. A compiled step of the point mass made
about 4000 of them, and they were half of its time (``benchmarks/profile_steps.py``).

A view made by :func:`borrow` has the same data, shape and strides but no meminfo (a null one, which Numba's counting
functions skip at once): whatever compiled code does with it costs no atomic operation, and a view or slice of it has
none either. It owns nothing, so the memory must stay alive as long as the view is used:

- borrow a function's own arguments, at its entry: whoever called it holds them until the call returns (the
  interpreter for a call from Python; for a call from compiled code, Numba releases the caller's variable or
  temporary only after the statement that uses it last). Never borrow an array the function makes itself and then
  keeps using only through the view: Numba frees an array after the last use of its own name, and the view would
  dangle;
- return nothing that is, or is a view of, a borrowed array, and store none in anything returned (return a copy):
  the caller may drop the original, and a view that reaches Python owns nothing (NumPy would read freed memory;
  ``tests/test_borrow.py`` checks what the step's kernels hand to Python).

``borrow`` takes an array, or a tuple or ``NamedTuple`` of them (nested), and leaves every other value as it is. Run as
Python (``NUMBA_DISABLE_JIT=1``) it returns its argument. Numbers are unchanged: the same memory is read and written.
"""

from __future__ import annotations

from typing import TypeVar

from numba.core import cgutils, types
from numba.extending import lower_builtin, type_callable
from numba.np.arrayobj import make_array

from ._jit import jit  # noqa: F401  (marks this module a kernel source: the cache guard of _jit watches it)

T = TypeVar("T")


def borrow(x: T) -> T:
    """``x`` with every array in it (nested tuples and ``NamedTuple``s included) replaced by a view without a meminfo
    (module docstring: only a function's own arguments, at its entry). As Python: ``x`` itself."""
    return x


def _view(context, builder, array, value):  # type: ignore[no-untyped-def]
    """LLVM: a view of the Numba array ``value`` (of type ``array``) with its data, shape and strides and a null
    meminfo and parent."""
    source = make_array(array)(context, builder, value=value)
    view = make_array(array)(context, builder)
    view.meminfo = cgutils.get_null_value(view.meminfo.type)
    view.parent = cgutils.get_null_value(view.parent.type)
    view.nitems = source.nitems
    view.itemsize = source.itemsize
    view.data = source.data
    view.shape = source.shape
    view.strides = source.strides
    return view._getvalue()


def _borrowed_value(context, builder, typ, value):  # type: ignore[no-untyped-def]
    """LLVM: ``value`` (of Numba type ``typ``) with every array in it, nested tuples included, made a :func:`_view`;
    any other member as it is, with a new reference (what a call's result is to its caller)."""
    if isinstance(typ, types.Array):
        return _view(context, builder, typ, value)
    if isinstance(typ, types.BaseTuple):
        out = value
        for i, member in enumerate(typ):
            item = _borrowed_value(context, builder, member, builder.extract_value(value, i))
            out = builder.insert_value(out, item, i)
        return out
    context.nrt.incref(builder, typ, value)
    return value


@type_callable(borrow)
def _type_borrow(context):  # type: ignore[no-untyped-def]
    """In compiled code ``borrow(x)`` has the type of ``x``."""

    def typer(x):  # type: ignore[no-untyped-def]
        return x

    return typer


@lower_builtin(borrow, types.Any)
def _lower_borrow(context, builder, signature, args):  # type: ignore[no-untyped-def]
    """``borrow(x)`` generated into the calling function itself, whatever the nesting (a compiled helper per structure
    type would be typed and compiled on its own: 10-31 of them took 10-12 s of a first run)."""
    return _borrowed_value(context, builder, signature.args[0], args[0])
