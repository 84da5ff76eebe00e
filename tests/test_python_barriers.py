"""Barriers of the user's own evaluated from compiled code (``iclsafe/barriers/python_calls.py``).

A set with a ``FunctionBarrier`` (or any ``Barrier`` without compiled formulas) keeps the whole step compiled and the
run in compiled chunks: the kernels call the barrier's Python methods through a C callback. Checked here against two
oracles: the same barrier as a built-in ``HalfPlane`` (an independent formula, compiled: the runs must agree to the
bit) and the same run step by step; and what a barrier raises must end the run as a call from Python would.
"""

from __future__ import annotations

import gc
import importlib
import math
from collections.abc import Callable
from typing import Any
from unittest import mock

import numpy as np
import pytest

from iclsafe.barriers import Barrier, FunctionBarrier, HalfPlane, python_calls
from iclsafe.exceptions import ConfigurationError
from iclsafe.scenarios import point_mass
from iclsafe.simulation.loop import ClosedLoop

COLUMNS = ("q", "v", "points", "u_nom", "u", "h", "psi", "theta_con", "slack", "theta_hat", "theta_ub", "lambda_min", "active",
           "infeasible")
FAR = 10.0  # [m]: x <= FAR, never reached by the point mass (its x stays in [-0.28, 0.12] over the first 3 s)


def with_extra(extra: Barrier, mode: str = "icl") -> ClosedLoop:
    """The point mass's loop with one more barrier in its set (the set's coordinates: the mass's x, y)."""
    module = importlib.import_module("iclsafe.scenarios.point_mass")
    shipped = module.BarrierSet
    with mock.patch.object(module, "BarrierSet", lambda barriers, **options: shipped(barriers=[*barriers, extra], **options)):
        return point_mass(mode=mode).loop


def far_function(value: Callable[[np.ndarray], Any] | None = None) -> FunctionBarrier:
    return FunctionBarrier(value or (lambda y: y[0] - FAR), lambda y: np.array([1.0, 0.0]), dim=2, name="far", linear=True)


def same_columns(a: Any, b: Any, steps: int) -> None:
    for name in COLUMNS:
        x, y = getattr(a.trace, name)[:steps], getattr(b.trace, name)[:steps]
        assert np.array_equal(x, y, equal_nan=True), name


@pytest.mark.parametrize("mode", ["robust", "icl"])
def test_a_function_barrier_runs_in_compiled_chunks_and_gives_the_built_in_barriers_numbers(mode: str) -> None:
    function_loop, built_in_loop = with_extra(far_function(), mode), with_extra(HalfPlane.from_coefficients([1.0, 0.0], -FAR, name="far"), mode)
    a, b = function_loop.run(3.0, keep_trace=True), built_in_loop.run(3.0, keep_trace=True)
    assert function_loop.chunk_refusal == "" and a.compiled_steps == b.compiled_steps == 3000
    assert function_loop.row_builder._fused is not None and not function_loop.row_builder.compiled  # (a row called back)
    same_columns(a, b, 3000)
    assert a.trace.h[:, -1].max() < -FAR + 0.5  # (the extra row's own value: x - 10 + margin, far inside)


def test_the_chunked_run_gives_the_per_step_runs_numbers_with_a_curved_function_barrier() -> None:
    """A curved barrier with its own derivative bounds (a disk kept out, in Python): the rows' curvature comes from
    the callback every step (icl, unknown parameters); the chunked run equals the run step by step."""
    centre, radius = np.array([0.6, 0.9]), 0.2

    def value(y: np.ndarray) -> float:
        return float(radius**2 - (y - centre) @ (y - centre))

    def gradient(y: np.ndarray) -> np.ndarray:
        return -2.0 * (y - centre)

    def bounds(y: np.ndarray, r: float) -> tuple[float, float, float]:
        return 2.0 * (float(np.linalg.norm(y - centre)) + r), 2.0, 0.0

    outcomes = []
    for chunked in (False, True):
        disk = FunctionBarrier(value, gradient, dim=2, name="python disk", hessian=lambda y: -2.0 * np.eye(2), derivative_bounds=bounds)
        loop = with_extra(disk)
        loop.chunked = chunked
        outcomes.append((loop.run(2.0, keep_trace=True), loop))
    (a, _), (b, loop) = outcomes
    assert loop.chunk_refusal == "" and a.compiled_steps == 0 and b.compiled_steps > 1900
    assert (a.status, a.steps) == (b.status, b.steps) == ("completed", 2000)
    same_columns(a, b, 2000)


def _stopping_run(make: Callable[[], Barrier], chunked: bool) -> Any:
    loop = with_extra(make())
    loop.chunked = chunked
    return loop.run(3.0, keep_trace=True)


def test_what_a_barrier_raises_inside_compiled_code_stops_the_run_where_the_per_step_path_stops() -> None:
    def value(y: np.ndarray) -> float:
        if y[0] < -0.2:
            raise ValueError(f"the user's barrier refuses x = {y[0]:.3f}")
        return float(y[0] - FAR)

    a, b = (_stopping_run(lambda: far_function(value), chunked) for chunked in (False, True))
    assert a.status == b.status == "stopped" and a.stop_reason == b.stop_reason and a.steps == b.steps
    assert b.stop_reason.startswith("ValueError: the user's barrier refuses x = -0.2") and 100 < b.steps < 3000
    assert b.compiled_steps > 0 and a.compiled_steps == 0
    same_columns(a, b, a.steps)
    python_calls.raise_pending()  # (nothing left over from the run)


def test_a_keyboard_interrupt_inside_a_barrier_interrupts_the_run_at_the_same_step_either_way() -> None:
    """Ctrl-C's KeyboardInterrupt raised while the barrier's method runs inside compiled code: the run ends
    ``interrupted`` at that step, as when the per-step path calls the method from Python."""

    def value(y: np.ndarray) -> float:
        if y[0] < -0.2:
            raise KeyboardInterrupt
        return float(y[0] - FAR)

    a, b = (_stopping_run(lambda: far_function(value), chunked) for chunked in (False, True))
    assert (a.status, a.stop_reason) == (b.status, b.stop_reason) == ("interrupted", "KeyboardInterrupt")
    assert a.steps == b.steps and 100 < b.steps < 3000 and b.compiled_steps > 0
    same_columns(a, b, a.steps)


class _WrongShape(Barrier):
    """A barrier of the user's own whose gradient has one entry too many."""

    dim, name, linear, certified = 2, "wrong shape", True, True

    def value(self, y: np.ndarray) -> float:
        return float(y[0] - FAR)

    def gradient(self, y: np.ndarray) -> np.ndarray:
        return np.array([1.0, 0.0, 0.0])

    def hessian(self, y: np.ndarray) -> np.ndarray:
        return np.zeros((2, 2))

    def derivative_bounds(self, y: np.ndarray, radius: float) -> tuple[float, float, float]:
        return 1.0, 0.0, 0.0


def test_a_gradient_of_the_wrong_shape_is_one_clear_error() -> None:
    with pytest.raises(ConfigurationError, match=r"barrier 'wrong shape': gradient returned shape \(3,\), expected \(2,\)"):
        with_extra(_WrongShape()).run(0.1)


def test_the_python_path_and_the_compiled_path_give_the_same_numbers() -> None:
    """The three calls as plain Python (what NUMBA_DISABLE_JIT=1 runs) and from compiled code."""
    from iclsafe._jit import jit

    @jit
    def compiled(params: np.ndarray, y: np.ndarray, back: np.ndarray) -> Any:
        g = np.zeros(2)
        h = python_calls.python_linearisation(params, y, 2, g)
        rows = python_calls.python_rows(params, y, 2, 0.25, g)
        return (python_calls.python_value(params, y, 2), h, g, python_calls.python_bounds(params, y, 2, 0.25), rows,
                python_calls.python_values(params, y, back, 2))

    centre = np.array([0.3, -0.1])
    disk = FunctionBarrier(lambda y: 0.04 - float((y - centre) @ (y - centre)), lambda y: -2.0 * (y - centre), dim=2,
                           derivative_bounds=lambda y, r: (2.0 * (float(np.linalg.norm(y - centre)) + r), 2.0, 0.0))
    owner = type("Owner", (), {})()
    params = np.array([float(python_calls.register(disk, owner)), 0.0, 0.0])
    y, back = np.array([0.5, 0.25]), np.array([0.45, 0.2])
    g = np.zeros(2)
    h = python_calls.python_linearisation(params, y, 2, g)
    expected_rows = python_calls.python_rows(params, y, 2, 0.25, np.zeros(2))
    got = compiled(params, y, back)
    assert got[0] == python_calls.python_value(params, y, 2) == disk.value(y) and got[1] == h
    assert np.array_equal(got[2], g) and np.array_equal(g, disk.gradient(y))
    assert got[3] == python_calls.python_bounds(params, y, 2, 0.25) == disk.derivative_bounds(y, 0.25)
    assert got[4] == expected_rows == (h, *disk.derivative_bounds(y, 0.25)[:2])
    assert got[5] == python_calls.python_values(params, y, back, 2) == (disk.value(y), disk.value(back))


def test_a_failed_call_gives_nan_and_its_exception_once() -> None:
    def broken(y: np.ndarray) -> float:
        raise ZeroDivisionError("inside the user's value")

    owner = type("Owner", (), {})()
    params = np.array([float(python_calls.register(far_function(broken), owner)), 0.0, 0.0])
    assert math.isnan(python_calls.python_value(params, np.array([0.1, 0.2]), 2))
    assert all(math.isnan(x) for x in python_calls.python_values(params, np.array([0.1, 0.2]), np.array([0.0, 0.0]), 2))
    with pytest.raises(ZeroDivisionError, match="inside the user's value"):
        python_calls.raise_pending()
    python_calls.raise_pending()  # (raised once: nothing is left)


def test_the_registry_lets_go_of_a_barrier_with_its_table() -> None:
    owner = type("Owner", (), {})()
    handle = python_calls.register(far_function(), owner)
    assert python_calls._BARRIERS[handle] is not None
    del owner
    gc.collect()
    assert python_calls._BARRIERS[handle] is None and handle in python_calls._FREE


def test_a_barrier_too_wide_for_the_exchange_is_refused() -> None:
    wide = FunctionBarrier(lambda y: 0.0, lambda y: np.zeros_like(y), dim=python_calls.MAX_DIM + 1, name="wide", linear=True)
    with pytest.raises(ConfigurationError, match=rf"barrier 'wide' has dimension {python_calls.MAX_DIM + 1}; the rows take 1 to"):
        python_calls.register(wide, type("Owner", (), {})())


def test_the_regions_are_reused_and_their_end_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    gc.collect()  # (earlier tests' garbage owners freed first: a region they free below would be the one handed out next)
    owner = type("Owner", (), {})()
    first = python_calls.register(far_function(), owner)
    del owner
    gc.collect()
    again = type("Owner", (), {})()
    assert python_calls.register(far_function(), again) == first  # (its region is free again)
    monkeypatch.setattr(python_calls, "_FREE", [])
    with pytest.raises(ConfigurationError, match=rf"{python_calls.REGIONS} barriers of your own are in use by live row builders"):
        python_calls.register(far_function(), again)
