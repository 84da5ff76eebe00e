"""The compiled row contract (iclsafe/rows/compiled.py): the filter reaches a form's row kernels only through it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest

from iclsafe.dynamics import _rows_kernels as K
from iclsafe.rows import RowArrays, prepare_rows, register_compiled_rows, rows_at, rows_usable
from iclsafe.scenarios import point_mass


def _prepared(mode: str = "robust"):  # type: ignore[no-untyped-def]
    """A point mass at its start, its rows' ``prepare`` structure and a context of the mode's box."""
    scenario = point_mass(mode=mode)
    loop = scenario.loop
    loop.dynamics.update(*loop.plant.state(), 0.0)
    prepare = loop.row_builder.step_arguments()
    lower, upper = loop.safety_filter._box
    deviation = 0.5 * (upper - lower)
    return loop, prepare, 0.5 * (lower + upper), deviation, float(np.linalg.norm(deviation)), lower


def test_the_contract_calls_the_registered_form_and_gives_named_rows() -> None:
    """From Python the contract dispatches on the structure's class to the form's own kernels: the rows equal the
    form's ``affine_rows`` called directly, bit for bit, as a RowArrays with the contract's shapes."""
    loop, prepare, theta_ref, deviation, deviation_norm, theta_lower = _prepared()
    assert type(prepare) is K.RowsPrepare and rows_usable(prepare, theta_lower)
    h, psi, target, y, at = prepare_rows(prepare, theta_ref, deviation, deviation_norm, theta_lower)
    u = np.array([0.3, -0.2])
    rows = rows_at(u, at)
    direct = K.affine_rows(u, at)
    assert isinstance(rows, RowArrays)
    for name in RowArrays._fields:
        assert np.array_equal(getattr(rows, name), getattr(direct, name)), name
    d, m, p = h.size, u.size, theta_ref.size
    shapes = {"a": (d, m), "phi": (d, p), "c": (d,), "remainder": (d,), "psi_next": (d,), "phi_u": (d, p, m), "c_u": (d, m)}
    assert {name: getattr(rows, name).shape for name in shapes} == shapes
    assert (rows.remainder >= 0.0).all() and rows.remainder.max() > 0.0  # (robust: the box is not one point)
    assert psi.shape == target.shape == (d,) and y.size == loop.row_builder._fused.ys.size


def test_the_layout_check_is_the_forms() -> None:
    """The Euler-Lagrange form needs its inertia scale (theta[0]) to keep a positive lower bound: the contract says so
    for the form, the filter does not test theta itself."""
    _, prepare, _, _, _, theta_lower = _prepared()
    assert rows_usable(prepare, theta_lower)
    assert not rows_usable(prepare, np.r_[0.0, theta_lower[1:]])
    assert rows_usable(prepare, np.r_[theta_lower[0], -1.0 * np.ones(theta_lower.size - 1)])


class _Unregistered(NamedTuple):
    x: float


def test_an_unregistered_structure_is_refused_with_the_registered_ones_named() -> None:
    with pytest.raises(TypeError, match=r"no compiled rows are registered for _Unregistered \(registered: .*RowsPrepare"):
        prepare_rows(_Unregistered(1.0), np.ones(1), np.zeros(1), 0.0, np.ones(1))
    with pytest.raises(TypeError, match=r"no compiled rows are registered for _Unregistered \(registered: .*RowsAt"):
        rows_at(np.zeros(1), _Unregistered(1.0))


def test_a_class_cannot_be_registered_twice_with_other_kernels() -> None:
    with pytest.raises(ValueError, match="RowsPrepare has compiled rows registered already"):
        register_compiled_rows(K.RowsPrepare, _Unregistered, K.affine_prepare, K.all_rows, K.affine_rows)
    register_compiled_rows(K.RowsPrepare, K.RowsAt, *_registered_kernels())  # (the same kernels again: a no-op)


def _registered_kernels():  # type: ignore[no-untyped-def]
    from iclsafe.rows import compiled

    kernels = compiled._BY_PREPARE[K.RowsPrepare]
    return kernels.prepare, kernels.rows_at, kernels.usable


def test_compiled_code_is_refused_an_unregistered_structure_when_it_compiles() -> None:
    """Inside compiled code the contract resolves the form at compile time: a structure no form registered fails the
    compile, with the same names."""
    import numba

    @numba.njit
    def call(u, at):  # type: ignore[no-untyped-def]
        return rows_at(u, at)

    with pytest.raises(TypeError, match=r"no compiled rows are registered for _Unregistered \(registered: .*RowsAt"):
        call(np.zeros(1), _Unregistered(1.0))
