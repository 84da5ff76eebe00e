"""The rows' quadratic-form bound over a box of parameter deviations (``dynamics._rows_kernels.quadratic_max``)
against every vertex multiplied out (the formula before the products were shared) and against the true maximum
of the form over the box, sampled."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from iclsafe.dynamics import _rows_kernels as K


def every_vertex(A: np.ndarray, radius: np.ndarray) -> float:
    """``max(0, max_x sum_j max(A_jj, 0) x_j x_j + sum_{k != j} A_jk x_j x_k)`` over all ``2^p`` vertices, each term
    multiplied out as ``(A_jk x_j) x_k`` and summed in index order."""
    p = radius.size
    best = 0.0
    for signs in itertools.product((-1.0, 1.0), repeat=p):
        x = np.asarray(signs) * radius
        value = 0.0
        for j in range(p):
            value += max(A[j, j], 0.0) * x[j] * x[j]
            for k in range(p):
                if k != j:
                    value += A[j, k] * x[j] * x[k]
        best = max(best, value)
    return best


@pytest.mark.parametrize("p", [0, 1, 2, 3, 5, 8])
def test_the_shared_products_give_every_vertex_multiplied_out_to_the_bit(p: int) -> None:
    rng = np.random.default_rng(p)
    for _ in range(40):
        A = rng.normal(size=(p, p)) * 10.0 ** rng.uniform(-6, 3)
        A = 0.5 * (A + A.T)
        radius = np.abs(rng.normal(size=p)) * 10.0 ** rng.uniform(-4, 1)
        radius[rng.random(p) < 0.2] = 0.0  # (known parameters: zero deviation)
        got = K.quadratic_max(A, radius)
        assert got == every_vertex(A, radius)  # (the same numbers in the same order: equal, not close)
        # and it bounds the form over the box (the diagonal clipped at 0 only raises it)
        x = rng.uniform(-1.0, 1.0, size=(2000, p)) * radius
        assert got >= np.einsum("sj,jk,sk->s", x, A, x).max(initial=0.0) - 1e-12 * (1.0 + abs(got))


def test_past_eight_parameters_it_is_the_entrywise_bound() -> None:
    rng = np.random.default_rng(9)
    A = rng.normal(size=(9, 9))
    radius = rng.uniform(0.1, 1.0, size=9)
    assert K.quadratic_max(A, radius) == pytest.approx(float(radius @ np.abs(A) @ radius), rel=1e-14)
