"""Small dense products written as loops, for the compiled kernels.

At the sizes of the per-step rows (a few joints, a few parameters) a BLAS call from Numba costs
more than its arithmetic (a 2 x 2 product: ~0.3 us for the call, a few ns for the sums), and a
kernel makes dozens of them per row. These loops allocate only their result. They sum in index
order, so a result can differ from NumPy's ``@`` in the last bits (BLAS may use another order or
fused multiply-adds); nothing in iclsafe depends on those bits.
"""

from __future__ import annotations

import numpy as np

from ._jit import jit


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
    r, n = A.shape
    out = np.empty(r)
    for i in range(r):
        acc = 0.0
        for j in range(n):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


@jit
def mm(A, B):  # type: ignore[no-untyped-def]
    """``A B``: ``A`` ``(r, n)``, ``B`` ``(n, c)``; shape ``(r, c)``."""
    r, n = A.shape
    c = B.shape[1]
    out = np.zeros((r, c))
    for i in range(r):
        for k in range(n):
            aik = A[i, k]
            if aik != 0.0:
                for j in range(c):
                    out[i, j] += aik * B[k, j]
    return out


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
