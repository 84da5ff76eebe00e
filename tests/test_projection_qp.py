"""The compiled projection solver against PIQP and SciPy on random QPs of the filter's shapes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls as scipy_nnls

from iclsafe import command
from iclsafe.campaign import settings
from iclsafe.exceptions import ConfigurationError
from iclsafe.filter import DEFAULT_SOLVER, PersistentPiqp, ProjectionQP, SafetyFilter, make_backend
from iclsafe.filter.backends.projection import nnls
from iclsafe.parameters import Box


def random_problem(rng: np.random.Generator, relaxed: bool) -> tuple[np.ndarray, ...]:
    """A filter-like QP: unit rows, an input box (one input unlimited now and then), P = I or diag(I, w I)."""
    m, d = int(rng.integers(1, 8)), int(rng.integers(0, 12))
    G = rng.normal(size=(d, m))
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    b = rng.normal(size=d) * 0.5
    lb, ub = -rng.uniform(0.5, 3.0, m), rng.uniform(0.5, 3.0, m)
    if rng.random() < 0.15:
        lb[0], ub[0] = -np.inf, np.inf
    q = -3.0 * rng.normal(size=m)
    P = np.eye(m)
    if relaxed:
        w = 1e6
        P = np.diag(np.r_[np.ones(m), np.full(d, w)])
        q = np.r_[q, np.full(d, w)]
        G = np.hstack([G, -np.eye(d)])
        lb, ub = np.r_[lb, np.zeros(d)], np.r_[ub, np.full(d, np.inf)]
    return P, q, G, b, lb, ub


def violation(x: np.ndarray, G: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    return float(max(np.max(G @ x - b, initial=0.0), np.max(lb - x, initial=0.0), np.max(x - ub, initial=0.0)))


def test_projection_agrees_with_piqp_on_random_filter_problems() -> None:
    """Same feasibility verdict on every problem; where feasible, feasible to round-off and never a worse objective
    than PIQP's answer (beyond PIQP's own tolerance), and the same input to PIQP's accuracy."""
    rng = np.random.default_rng(0)
    feasible = infeasible = 0
    worst_gap = worst_violation = 0.0
    for trial in range(1500):
        P, q, G, b, lb, ub = random_problem(rng, relaxed=trial % 5 == 0)
        ours, piqp = ProjectionQP(), PersistentPiqp()
        ours.setup(P)
        piqp.setup(P)
        x, status = ours.solve(q, G, b, lb, ub)
        y, piqp_status = piqp.solve(q, G, b, lb, ub)
        assert (x is None) == (y is None), (trial, status, piqp_status)
        if x is None:
            assert status == "primal_infeasible"
            infeasible += 1
            continue
        feasible += 1
        worst_violation = max(worst_violation, violation(x, G, b, lb, ub))
        f_ours, f_piqp = 0.5 * x @ P @ x + q @ x, 0.5 * y @ P @ y + q @ y
        # (the relaxed QP's slacks weigh w = 1e6 and come out to ~1e-9: its objective is compared to w 1e-8; the filter
        # applies only its input, which is compared below like the plain QP's)
        slack_weight = P[-1, -1] if trial % 5 == 0 else 1.0
        assert f_ours <= f_piqp + 1e-7 * (1.0 + abs(f_piqp)) + 1e-8 * slack_weight * b.size, trial
        m = lb.size - (b.size if trial % 5 == 0 else 0)
        worst_gap = max(worst_gap, float(np.max(np.abs(x[:m] - y[:m]))))
    assert feasible > 500 and infeasible > 200
    assert worst_violation <= 1e-9
    assert worst_gap <= 1e-4  # (PIQP stops at eps_abs 1e-9 on the KKT residual; degenerate vertices move its x more)


def test_nnls_matches_scipy() -> None:
    rng = np.random.default_rng(1)
    for _ in range(300):
        r, k = int(rng.integers(2, 9)), int(rng.integers(1, 30))
        A, rhs = rng.normal(size=(r, k)), rng.normal(size=r)
        ours, _, converged = nnls(A, rhs, 1000)
        theirs, _ = scipy_nnls(A, rhs)
        assert converged
        assert np.all(ours >= 0.0)
        assert np.linalg.norm(A @ ours - rhs) <= np.linalg.norm(A @ theirs - rhs) + 1e-12


def test_projection_is_exact_on_a_known_vertex() -> None:
    """Projecting (2, 2) onto {x1 + x2 <= 1, x1 - x2 <= 0} in the box [-5, 5]^2 gives the vertex's neighbour
    (0.5, 0.5) exactly (only the first row is active)."""
    solver = make_backend("projection")
    solver.setup(np.eye(2))
    G = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2.0)
    x, status = solver.solve(np.array([-2.0, -2.0]), G, np.array([1.0, 0.0]) / np.sqrt(2.0), np.full(2, -5.0), np.full(2, 5.0))
    assert status == "solved"
    assert x is not None and np.max(np.abs(x - 0.5)) <= 1e-15


def test_projection_refuses_a_general_cost_and_a_bad_iteration_limit() -> None:
    with pytest.raises(ConfigurationError, match=r"diagonal cost matrix.*P=\[\[1.0, 0.5\], \[0.5, 1.0\]\].*solver='piqp'"):
        ProjectionQP().setup(np.array([[1.0, 0.5], [0.5, 1.0]]))
    for bad in (0, -3, 2.5, True, "500"):
        with pytest.raises(ConfigurationError, match=rf"max_iter must be a whole number >= 1, got {bad!r}"):
            ProjectionQP(max_iter=bad)  # type: ignore[arg-type]


def test_one_default_solver_everywhere() -> None:
    """The filter, the campaign settings and the command (which imports nothing heavy) default to one solver."""
    assert DEFAULT_SOLVER == "projection" == command.DEFAULT_SOLVER == settings.CampaignSettings.solver
    assert SafetyFilter(Box([0.5], [2.0]), [-1.0], [1.0]).solver == DEFAULT_SOLVER
    assert set(settings.MODES) == set(command.MODES)
