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

from typing import Any, TypeVar

from numba.core import cgutils, types
from numba.extending import intrinsic, overload
from numba.np.arrayobj import make_array

from ._jit import jit  # noqa: F401  (marks this module a kernel source: the cache guard of _jit watches it)

T = TypeVar("T")


def borrow(x: T) -> T:
    """``x`` with every array in it (nested tuples and ``NamedTuple``s included) replaced by a view without a meminfo
    (module docstring: only a function's own arguments, at its entry). As Python: ``x`` itself."""
    return x


@intrinsic
def _without_meminfo(typingctx, array):  # type: ignore[no-untyped-def]
    """A view of ``array`` (a Numba array) with the same data, shape and strides and a null meminfo and parent."""
    if not isinstance(array, types.Array):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        source = make_array(array)(context, builder, value=args[0])
        view = make_array(array)(context, builder)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        view.nitems = source.nitems
        view.itemsize = source.itemsize
        view.data = source.data
        view.shape = source.shape
        view.strides = source.strides
        return view._getvalue()  # (a new reference: with no meminfo, counting it does nothing)

    return array(array), codegen


@overload(borrow)
def _borrow(x):  # type: ignore[no-untyped-def]
    if isinstance(x, types.Array):
        return lambda x: _without_meminfo(x)
    if isinstance(x, types.BaseTuple):
        items = ", ".join(f"borrow(x[{i}])" for i in range(len(x)))
        scope: dict[str, Any] = {"borrow": borrow}
        if isinstance(x, types.BaseNamedTuple):
            scope["cls"] = x.instance_class
            body = f"cls({items})"
        else:
            body = f"({items}{',' if len(x) == 1 else ''})"
        exec(f"def rebuilt(x):\n    return {body}\n", scope)  # noqa: S102 - the source is the tuple's own arity
        return scope["rebuilt"]
    return lambda x: x
