"""Every row builder's slopes in the input and in the parameters against finite differences of its own rows.

One generic check through the row contract only (``RowBuilder.prepare(context).at(u)``), as mink checks every
task's Jacobian: for each builder, at random states, inputs and contexts,

- **in u**: the exact row at the input it is built for, ``V(u) = a(u) u + phi(u) theta + c(u)`` (the rows rebuilt at
  every ``u``; ``theta`` the context's reference), has the derivative the filter's first-order model uses,
  ``a + phi_u^T theta + c_u``. The rigid-body rows' ``c_u`` includes the slope of their remainder (the part of ``c``
  that bounds what is second order in ``theta``) but for its curvature term, which ``V`` then holds at its value at
  ``u`` (on the rows that evaluate their barriers set by set, ``RigidBodyStepRows``, whose barrier step can be
  replaced; the fused rows the filter uses are checked equal to them below); the Euler-Lagrange and paper-form rows' does not (:data:`MODELS_REMAINDER`), and for them the remainder is
  left out of ``V``;
- **in theta**: with the parameters known (a context of one point ``theta``), the exact row
  ``R(theta) = a u + phi theta + c`` built there has the derivative ``phi``.

The derivatives are central differences at five step sizes; the best agreement must be within ``TOLERANCE``
relative (a slope with a term missing is off by 1e-3 or more: the mutation test below).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from iclsafe.dynamics.rigid_body_rows import RigidBodyStepRows
from iclsafe.rows import BoundContext, ConstraintRows
from iclsafe.scenarios import light_arm, panda, paper_example, payload, point_mass, two_link_arm

TOLERANCE = 1e-6
STEPS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)  # (the smallest for servos: one unit of their ctrl is kp N m)
MODELS_REMAINDER = {"payload"}
"""The scenarios whose rows' ``c_u`` includes the remainder's slope in ``u`` (the rigid-body form)."""
SCENARIOS: dict[str, Callable[..., Any]] = {
    "point_mass": point_mass, "two_link_arm": two_link_arm, "panda": panda, "light_arm": light_arm,
    "paper_example": paper_example, "payload": payload,
}
NAMES = [pytest.param(name, marks=pytest.mark.xdist_group("payload")) if name == "payload" else name for name in sorted(SCENARIOS)]
"""The scenarios as test parameters (the payload arm's in the worker that compiles its kernels: README, the test command)."""


def _context(theta: np.ndarray, deviation: np.ndarray) -> BoundContext:
    return BoundContext(theta, deviation, float(np.linalg.norm(deviation)), theta - deviation)


def _model_slope(rows: ConstraintRows, theta: np.ndarray) -> np.ndarray:
    """The filter's first-order model of the exact row in ``u``: ``a + phi_u^T theta + c_u``, shape ``(d, m)``."""
    slope = rows.a.copy()
    if rows.phi_u is not None:
        slope += np.einsum("ipm,p->im", rows.phi_u, theta)
    if rows.c_u is not None:
        slope += rows.c_u
    return slope


def _best_difference(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, expected: np.ndarray) -> float:
    """The smallest relative gap, over :data:`STEPS`, between ``expected`` ``(d, n)`` and central differences of ``f``
    at ``x`` ``(n,)``."""
    best = np.inf
    for size in STEPS:
        columns = []
        for j in range(x.size):
            h = size * max(1.0, abs(float(x[j])))
            e = np.zeros_like(x)
            e[j] = h
            columns.append((f(x + e) - f(x - e)) / (2.0 * h))
        fd = np.stack(columns, axis=1)
        best = min(best, float(np.abs(fd - expected).max()) / (1.0 + float(np.abs(expected).max())))
    return best


def _states(name: str, count: int = 4):  # type: ignore[no-untyped-def]
    """The scenario's row builder at ``count`` random states near its start: ``(builder, theta, deviation, u)`` each,
    ``theta`` inside the parameter box, ``deviation`` 5 % of the box's widths and ``u`` in the state's input box."""
    loop = SCENARIOS[name](mode="icl").loop
    dyn, builder = loop.dynamics, loop.row_builder
    q0, v0 = loop.initial_state
    lower, upper = loop.safety_filter._box
    rng = np.random.default_rng(7)
    for _ in range(count):
        dyn.update(q0 + rng.uniform(-0.05, 0.05, q0.size), rng.uniform(-0.3, 0.3, v0.size), 0.0)
        theta = np.clip(loop.estimator.theta_hat, lower, upper)
        box = builder.input_box()  # (force-limited servos: the controls whose force MuJoCo does not clip here)
        u = np.clip(rng.uniform(-2.0, 2.0, dyn.n_inputs), dyn.u_lower, dyn.u_upper) if box is None else rng.uniform(*box)
        yield builder, theta, 0.05 * (upper - lower), u


def _hold_curvature(step: Any, u: np.ndarray) -> None:
    """Hold the rigid-body rows' curvature term (the barriers' second-order bound over the step's reach, which their
    ``c_u`` leaves out) at its value at ``u``: ``step.barriers_at`` then returns that curvature at every input."""
    original = step.barriers_at
    held = original(*_reach(step, u))[2].copy()

    def barriers_at(q1: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h1, grad1, _ = original(q1, reach)
        return h1, grad1, held

    step.barriers_at = barriers_at


def _reach(step: Any, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    _, q1, reach = step.at_with_reach(u)
    return q1, reach


@pytest.mark.parametrize("name", NAMES)
def test_the_rows_slope_in_u_is_the_derivative_of_the_exact_row(name: str) -> None:
    worst, checked = 0.0, 0
    for builder, theta, deviation, u in _states(name):
        for dev in (np.zeros_like(deviation), deviation):
            step = builder.prepare(_context(theta, dev))
            if name in MODELS_REMAINDER:
                step = RigidBodyStepRows(builder, _context(theta, dev))
                _hold_curvature(step, u)

            def exact(x: np.ndarray, step: Any = step, theta: np.ndarray = theta) -> np.ndarray:
                rows = step.at(x)
                value = rows.a @ x + rows.phi @ theta + rows.c
                return value if name in MODELS_REMAINDER else value - rows.remainder

            worst = max(worst, _best_difference(exact, u, _model_slope(step.at(u), theta)))
            checked += 1
    assert checked == 8 and worst <= TOLERANCE, f"{name}: {worst:.2e}"


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_the_fused_rigid_body_rows_are_the_set_by_set_rows() -> None:
    """The rows the filter uses on the payload arm (every barrier set in one compiled call, MuJoCo's kinematics called
    from compiled code) against the same kernels with the barriers evaluated set by set in Python: equal to round-off,
    at every state, context and input of the checks above and with the whole box allowed."""
    worst, checked = 0.0, 0
    for builder, theta, deviation, u in _states("payload"):
        assert builder.step_arguments() is not None  # (the fused rows)
        for dev in (np.zeros_like(deviation), deviation, 5.0 * deviation):
            fused, by_set = builder.prepare(_context(theta, dev)), RigidBodyStepRows(builder, _context(theta, dev))
            for x in (u, 0.5 * u):
                a, b = fused.at(x), by_set.at(x)
                for name in ("a", "phi", "c", "remainder", "psi_next", "phi_u", "c_u", "h", "psi", "target", "y"):
                    f, g = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
                    assert np.array_equal(np.isfinite(f), np.isfinite(g)), name
                    scale = max(float(np.abs(g[np.isfinite(g)]).max(initial=0.0)), 1e-300)
                    worst = max(worst, float(np.abs(f - g)[np.isfinite(g)].max(initial=0.0)) / scale)
                checked += 1
    assert checked == 24 and worst <= 1e-12, f"{worst:.2e}"


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_the_curvature_slope_the_rigid_body_rows_leave_out_is_small() -> None:
    """What ``ConstraintRows.c_u`` says of the rigid-body rows: their slope without the curvature term's is within a
    few 1e-6 of the whole row's (measured 1.7e-6 to 3.7e-6 on the payload arm's states), not exact (so holding it in
    the check above is what makes that one exact)."""
    worst = 0.0
    for builder, theta, deviation, u in _states("payload"):
        step = builder.prepare(_context(theta, deviation))

        def exact(x: np.ndarray, step: Any = step, theta: np.ndarray = theta) -> np.ndarray:
            rows = step.at(x)
            return rows.a @ x + rows.phi @ theta + rows.c

        worst = max(worst, _best_difference(exact, u, _model_slope(step.at(u), theta)))
    assert TOLERANCE < worst <= 1e-5, f"{worst:.2e}"


@pytest.mark.parametrize("name", NAMES)
def test_the_rows_coefficients_of_theta_are_the_derivative_of_the_exact_row(name: str) -> None:
    worst = 0.0
    for builder, theta, _, u in _states(name, count=2):
        def exact(t: np.ndarray, builder: Any = builder, u: np.ndarray = u) -> np.ndarray:
            rows = builder.prepare(_context(t, np.zeros_like(t))).at(u)
            return rows.a @ u + rows.phi @ t + rows.c

        phi = builder.prepare(_context(theta, np.zeros_like(theta))).at(u).phi
        assert np.abs(phi).max() > 0.0
        worst = max(worst, _best_difference(exact, theta, phi))
    assert worst <= TOLERANCE, f"{name}: {worst:.2e}"


def test_a_slope_with_a_term_missing_fails_the_check() -> None:
    """The check can fail: the model slope without its ``phi_u`` term (how the uncertain term moves with ``u``), on the
    light arm (armature and known damping: the inertia's uncertain part moves with the input)."""
    gaps = []
    for builder, theta, deviation, u in _states("light_arm", count=2):
        step = builder.prepare(_context(theta, deviation))
        rows = step.at(u)

        def exact(x: np.ndarray, step: Any = step, theta: np.ndarray = theta) -> np.ndarray:
            r = step.at(x)
            return r.a @ x + r.phi @ theta + r.c - r.remainder

        gaps.append(_best_difference(exact, u, _model_slope(rows._replace(phi_u=None), theta)))
    assert min(gaps) > 1e3 * TOLERANCE, gaps
