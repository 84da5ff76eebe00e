"""The seed paper's Section VI example through the same estimator and filter."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import run_demo
from iclsafe import ConfigurationError
from iclsafe.barriers import BarrierSet, Cubic, HalfPlane, Linear, Parabola
from iclsafe.parameters import Ball
from iclsafe.dynamics import RegressorDynamics
from iclsafe.plants import EulerPlant
from iclsafe.scenarios import PAPER_MODEL, PaperExampleConfig, paper_example
from iclsafe.scenarios.scenario import RunResult


def test_paper_form_identity_residual() -> None:
    """z_k - Y_k theta <= 1e-9 for random states, times and inputs (explicit Euler is what ICL assumes)."""
    theta = np.array([5.0, 10.0, 15.0, 20.0])
    plant = EulerPlant(PAPER_MODEL, theta, 1e-3)
    dynamics = RegressorDynamics(PAPER_MODEL, 1e-3)
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(500):
        x = rng.uniform(-5, 5, 2)
        plant.reset(x)
        for _ in range(rng.integers(0, 3)):  # random time offset
            plant.step(np.zeros(2))
        x = plant.state()[0]
        dynamics.update(x, np.zeros(0), plant.time)
        u = rng.uniform(-200, 200, 2)
        applied = plant.step(u)
        Y, z = dynamics.icl_increment(applied, plant.state()[0], np.zeros(0))
        worst = max(worst, float(np.max(np.abs(Y @ theta - z))))
    assert 0.0 < worst <= 1e-9


@pytest.mark.parametrize("dt", [1e-3, 5e-3, 2e-2])
def test_paper_rows_bound_the_euler_step(dt: float) -> None:
    """B' - T <= dt R on the true Euler step, R the row at the true theta and at the input it was built for;
    equality for the half-plane (eq. 12 made exact), and for every barrier when theta is known.

    Random states, inputs, and what the filter allows (estimate within theta_UB of the truth).
    """
    from iclsafe.filter import SafetyFilter

    theta = np.array([5.0, 10.0, 15.0, 20.0])
    sets = [BarrierSet([HalfPlane.from_coefficients([1.0, 1.0], -5.0, normalize=False), Parabola(5.0)], gamma=Cubic(2.0))]
    dynamics = RegressorDynamics(PAPER_MODEL, dt)
    builder = dynamics.bind(sets)
    filt = SafetyFilter(Ball(43.0, dim=4), [-np.inf, -np.inf], [np.inf, np.inf], mode="icl")
    rng = np.random.default_rng(1)
    plant = EulerPlant(PAPER_MODEL, theta, dt)
    for k in range(200):
        x, u = rng.uniform(-4, 4, 2), rng.uniform(-50, 50, 2)
        ub = rng.uniform(0.0, 10.0) if k % 4 else 0.0
        theta_hat = theta + ub * rng.uniform() * rng.normal(size=4) / 2.0
        theta_hat = theta + (theta_hat - theta) * min(1.0, ub / max(np.linalg.norm(theta_hat - theta), 1e-300))
        dynamics.update(x, np.zeros(0), 0.0)
        rows = builder.rows(filt.context(theta_hat, ub), u)
        plant.reset(x)
        plant.step(u)
        B1 = np.array([float(b.value(plant.state()[0])) for b in sets[0].barriers])
        R = rows.a @ u + rows.phi @ theta + rows.c
        assert np.all(B1 - rows.target <= dt * R + 1e-9 * (1 + np.abs(B1))), (B1 - rows.target, dt * R)
        assert B1[0] - rows.target[0] == pytest.approx(dt * R[0], abs=1e-9 * (1 + abs(B1[0])))
        if ub == 0.0:
            np.testing.assert_allclose(B1 - rows.target, dt * R, atol=1e-9 * (1 + np.abs(B1).max()))
    assert float(rows.h[0]) == pytest.approx(x[0] + x[1] - 5.0)  # the paper's B_1 value, not rescaled


def test_theta_hat_0_must_be_within_vartheta_bar() -> None:
    from dataclasses import replace

    with pytest.raises(ConfigurationError, match=r"more than vartheta_bar=22.0"):
        paper_example(config=replace(PaperExampleConfig(), theta_hat_0=(0.0, 0.0, 0.0, 0.0)))


@pytest.fixture(scope="module")
def full_runs() -> dict[str, RunResult]:
    return {mode: paper_example(mode).run(30.0) for mode in ("icl", "robust")}


def _peaks(result: RunResult) -> tuple[float, float]:
    trace = result.trace
    t, hmax = trace.time[: trace.steps], trace.max_barrier()
    return float(hmax[t < 7.3].max()), float(hmax[t >= 10.4].max())


def test_headline_numbers_over_30_seconds(full_runs: dict[str, RunResult]) -> None:
    s = full_runs["icl"].summary
    assert s.steps == 30_000
    assert s.barrier_violation_steps == 0 and s.bound_violation_steps == 0 and s.infeasible_steps == 0
    assert s.certificate_resets == [] and full_runs["robust"].summary.certificate_resets == []  # no false alarm
    early, late = _peaks(full_runs["icl"])
    assert -1.8 <= early <= -0.75, early  # paper: -1.18
    assert -0.03 <= late <= -0.007, late  # paper: -0.014
    _, late_robust = _peaks(full_runs["robust"])
    assert abs(late_robust) >= 5 * abs(late), (late_robust, late)  # the conservativeness the paper removes
    assert full_runs["robust"].summary.barrier_violation_steps == 0


def test_error_and_certificate_decay_together(full_runs: dict[str, RunResult]) -> None:
    result = full_runs["icl"]
    trace = result.trace
    error = trace.theta_error(np.array([5.0, 10.0, 15.0, 20.0]))
    bound = trace.theta_ub[: trace.steps]
    assert np.all(error <= bound)  # Fig. 2b: theta_UB upper-bounds ||theta_tilde|| at every step
    assert bound[0] == 22.0 and error[0] == pytest.approx(np.sqrt(150.0))
    assert bound[-1] < 1e-5 * bound[0] and error[-1] < 1e-10 * error[0]
    # non-increasing until the round-off floor (before excitation only the ~1e-14 rounding term can add)
    decaying = bound[bound > 1e-5]
    assert np.all(np.diff(decaying) <= 1e-12 * decaying[:-1])


def test_demo_through_the_command_line(tmp_path: Path) -> None:
    js, figs = tmp_path / "paper.json", tmp_path / "figs"
    out = run_demo("paper_example.py", "--duration", "2", "--summary", str(js), "--figures", str(figs), "--rrd", str(tmp_path / "p.rrd"))
    assert out.returncode == 0, out.stderr
    summary = json.loads(js.read_text())
    assert summary["scenario"] == "paper_example" and summary["steps"] == 2000
    assert summary["theta_true"] == [5.0, 10.0, 15.0, 20.0]
    assert summary["barrier_violation_steps"] == 0 and summary["bound_violation_steps"] == 0
    for name in ("paper_fig1_icl.png", "paper_fig2_icl.png"):
        data = (figs / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "paper's headline" in out.stdout and (tmp_path / "p.rrd").stat().st_size > 10_000


def test_demo_compare_writes_the_comparison_figure(tmp_path: Path) -> None:
    out = run_demo("paper_example.py", "--compare", "--duration", "1", "--figures", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "paper_compare.png").stat().st_size > 20_000
    assert {p.name for p in tmp_path.glob("paper_fig1_*.png")} == {"paper_fig1_icl.png", "paper_fig1_robust.png", "paper_fig1_oracle.png"}


def test_demo_bad_input(tmp_path: Path) -> None:
    out = run_demo("paper_example.py", "--theta-hat-0", "0", "0", "0", "0", "--duration", "1")
    assert out.returncode == 2 and "more than vartheta_bar=22.0" in out.stderr and "Traceback" not in out.stderr
    out = run_demo("paper_example.py", "--initial-q", "0", "6", "--duration", "1")
    assert out.returncode == 2 and "barrier 'B1' has h=1 > 0" in out.stderr


def test_the_compiled_paper_rows_equal_the_rows_built_set_by_set() -> None:
    """The builder's one-table rows (compiled, the filter's one-call step builds them) against the same sets' rows
    built set by set in Python (:class:`RegressorStepRows`), for known and uncertain parameters (a per-coordinate
    deviation, a norm bound, both): the same numbers to the bit."""
    from iclsafe.dynamics.regressor_rows import RegressorStepRows
    from iclsafe.rows import BoundContext

    sets = [
        BarrierSet([HalfPlane.from_coefficients([1.0, 1.0], -5.0, normalize=False), Parabola(5.0)], gamma=Cubic(2.0)),
        BarrierSet([HalfPlane.from_coefficients([-1.0, 1.0], -4.0, name="B2", normalize=False)], gamma=Linear(3.0), margin=0.2),
    ]
    dynamics = RegressorDynamics(PAPER_MODEL, 1e-3)
    builder = dynamics.bind(sets)
    rng = np.random.default_rng(3)
    checked = 0
    for k in range(60):
        dynamics.update(rng.uniform(-4, 4, 2), np.zeros(0), float(rng.uniform(0, 30)))
        ref = rng.uniform(-20, 20, 4)
        deviation = [np.zeros(4), rng.uniform(0, 10, 4), np.full(4, np.inf), rng.uniform(0, 10, 4)][k % 4]
        norm = [0.0, np.inf, float(rng.uniform(0, 20)), float(rng.uniform(0, 20))][k % 4]
        context = BoundContext(ref, deviation, norm, ref - deviation)
        compiled, python = builder.prepare(context), RegressorStepRows(builder, context)
        assert type(compiled).__name__ == "_CompiledRegressorStepRows"
        for u in rng.uniform(-50, 50, (3, 2)):
            a, b = compiled.at(u), python.at(u)
            for name in ("a", "phi", "c", "h", "psi", "target", "remainder", "psi_next", "y"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), (k, name)
            assert (k % 4 == 0) == (not a.remainder.any())
            checked += 1
    assert checked == 180
