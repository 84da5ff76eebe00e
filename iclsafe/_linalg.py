"""Small dense products written as loops, for the compiled kernels.

At the sizes of the per-step rows (a few joints, a few parameters) a BLAS call from Numba costs
more than its arithmetic (a 2 x 2 product: ~0.3 us for the call, a few ns for the sums), and a
kernel makes dozens of them per row. These loops allocate only their result. They sum in index
order, so a result can differ from NumPy's ``@`` in the last bits (BLAS may use another order or
fused multiply-adds); nothing in iclsafe depends on those bits.
"""

from __future__ import annotations

import numpy as np

from ._jit import inline_jit, jit


@jit
def dot(x, y):  # type: ignore[no-untyped-def]
    """``x^T y`` for two vectors of one length."""
    out = 0.0
    for j in range(x.size):
        out += x[j] * y[j]
    return out


@jit
def mv(A, x):  # type: ignore[no-untyped-def]
    """``A x``: ``A`` ``(r, n)``, ``x`` ``(n,)``; shape ``(r,)``."""
    out = np.empty(A.shape[0])
    mv_into(A, x, out)
    return out


@jit
def mv_into(A, x, out):  # type: ignore[no-untyped-def]
    """``out = A x`` (the numbers of :func:`mv`, into ``out`` ``(r,)``, which may be a strided view)."""
    r, n = A.shape
    for i in range(r):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] = acc


@jit
def mm(A, B):  # type: ignore[no-untyped-def]
    """``A B``: ``A`` ``(r, n)``, ``B`` ``(n, c)``; shape ``(r, c)``. Each entry sums, in index order, the products of
    the nonzero entries of ``A``'s row (a zero entry adds nothing, not even ``0 * inf``)."""
    out = np.empty((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        vm_into(A[i], B, out[i])
    return out


@inline_jit
def vm_into(x, B, out):  # type: ignore[no-untyped-def]
    """``out = x^T B`` as a row of :func:`mm` (``x`` ``(n,)``, ``B`` ``(n, c)``, ``out`` ``(c,)``, a view allowed)."""
    for j in range(out.size):
        out[j] = 0.0
    for k in range(x.size):
        xk = x[k]
        if xk != 0.0:
            for j in range(out.size):
                out[j] += xk * B[k, j]


@jit
def bilinear(x, A, y):  # type: ignore[no-untyped-def]
    """``x^T A y``: ``A`` ``(r, n)``, ``x`` ``(r,)``, ``y`` ``(n,)``."""
    r, n = A.shape
    out = 0.0
    for i in range(r):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * y[j]
        out += x[i] * acc
    return out
