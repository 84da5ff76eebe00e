"""``iclsafe._borrow.borrow``: views of the caller's arrays without a meminfo, for compiled code (the compiled chunk's
arguments). Checked inside compiled code: the same memory (a write through the view is the caller's), the same shapes
and values, no meminfo (so no reference is counted), nested structures rebuilt as they were, other values kept."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array

from iclsafe._borrow import borrow


class Inner(NamedTuple):
    a: np.ndarray
    scale: float


class Outer(NamedTuple):
    inner: Inner
    pair: tuple  # type: ignore[type-arg]
    flag: bool
    b: np.ndarray


@intrinsic
def _meminfo_address(typingctx, array):  # type: ignore[no-untyped-def]
    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.ptrtoint(make_array(array)(context, builder, value=args[0]).meminfo, ir.IntType(64))

    return types.int64(array), codegen


@njit
def _borrowed_and_written(outer):  # type: ignore[no-untyped-def]
    view = borrow(outer)
    view.inner.a[0, 1] = -7.0  # through the view: the caller's array
    view.pair[1][2] += 1.0
    row = view.b[1:]  # a slice of a borrowed view has no meminfo either
    addresses = (_meminfo_address(view.inner.a), _meminfo_address(view.pair[0]), _meminfo_address(view.pair[1]),
                 _meminfo_address(view.b), _meminfo_address(row))
    owned = (_meminfo_address(outer.inner.a), _meminfo_address(outer.b))
    total = view.inner.a.sum() + view.pair[0].sum() + view.b.sum() + view.inner.scale
    return addresses, owned, total, view.flag, view.inner.a.shape, view.b.strides


def test_borrowed_views_share_the_callers_memory_and_carry_no_meminfo() -> None:
    a = np.arange(6.0).reshape(2, 3)
    counts = np.array([1, 2, 3], dtype=np.int64)
    ones = np.ones(4)
    b = np.arange(10.0)[::2]  # a strided view of the caller's
    outer = Outer(Inner(a, 0.5), (counts, ones), True, b)
    addresses, owned, total, flag, shape, strides = _borrowed_and_written(outer)
    assert addresses == (0, 0, 0, 0, 0)
    assert all(address != 0 for address in owned)  # (the arguments themselves have one)
    assert a[0, 1] == -7.0 and ones[2] == 2.0  # written through the views
    assert total == (15.0 - 1.0 - 7.0) + 6.0 + 20.0 + 0.5
    assert flag is True and shape == (2, 3) and strides == (16,)


def test_borrow_as_python_is_the_object_itself() -> None:
    outer = Outer(Inner(np.zeros(2), 1.0), (np.zeros(1), np.ones(1)), False, np.zeros(3))
    assert borrow(outer) is outer and borrow(3.0) == 3.0


def _unowned(value, path="out"):  # type: ignore[no-untyped-def]
    """The paths of the arrays in ``value`` (nested tuples) that own nothing: a borrowed view returned to Python has
    no base and does not own its data (NumPy would read memory nobody keeps alive)."""
    if isinstance(value, np.ndarray):
        return [] if value.flags.owndata or value.base is not None else [path]
    if isinstance(value, tuple):
        return [p for i, item in enumerate(value) for p in _unowned(item, f"{path}[{i}]")]
    return []


@njit
def _returns_a_borrowed_view(x):  # type: ignore[no-untyped-def]
    return borrow(x)[1:]


def test_no_borrowed_array_leaves_the_steps_kernels() -> None:
    """The kernels that borrow their arguments return arrays of their own: every array ``whole_step`` hands to Python
    over a run step by step (point mass in three modes, the 7-joint arm's chains in icl) is owned. The check finds a
    borrowed view when one is returned."""
    import iclsafe.filter.safety_filter as safety_filter
    from iclsafe.scenarios import panda, point_mass

    assert _unowned(_returns_a_borrowed_view(np.arange(3.0))) == ["out"]
    real = safety_filter._S.whole_step
    seen: list[str] = []
    calls = [0]

    def checked(*args):  # type: ignore[no-untyped-def]
        out = real(*args)
        calls[0] += 1
        seen.extend(_unowned(out))
        return out

    for make in (lambda: point_mass(mode="robust"), lambda: point_mass(mode="icl"), lambda: point_mass(mode="oracle"),
                 lambda: panda(mode="icl")):
        loop = make().loop
        loop.chunked = False
        safety_filter._S.whole_step = checked
        try:
            loop.run(0.2)
        finally:
            safety_filter._S.whole_step = real
    assert calls[0] > 600 and seen == []
