"""The seed paper's Section VI example (eq. 24-26), through the same estimator and filter."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from ..filter import DEFAULT_SOLVER
from ..barriers import BarrierSet, Cubic, HalfPlane, Parabola
from ..control import EllipticSpiral, FirstOrderTracking
from ..dynamics import RegressorDynamics, RegressorModel
from ..exceptions import ConfigurationError
from ..filter import Mode
from ..parameters import Ball
from ..plants import EulerPlant
from .assembly import EstimatorSettings, closed_loop
from .scenario import Drawing, Scenario


def paper_regressor(x: NDArray[np.float64], t: float) -> NDArray[np.float64]:
    """``Y(x, t)`` of eq. 24, shape ``(2, 4)``."""
    x1, x2 = float(x[0]), float(x[1])
    return np.array([[x1 * x1, np.sin(x2), 0.0, 0.0], [0.0, x2 * np.sin(t), x1, x1 * x2]])


PAPER_MODEL = RegressorModel(paper_regressor, np.eye(2), n_states=2, n_inputs=2, n_theta=4)  # g = I (eq. 24)


@dataclass(frozen=True)
class PaperExampleConfig:
    """Settings of the Section VI example.

    Given by the paper: ``theta = [5, 10, 15, 20]``, ``c = 5``, ``gamma_i = K_b B_i^3``,
    ``theta_bar = 43``, ``vartheta_bar = 22``, ``x_d = 0.27 t [2 cos t, sin t]``, the
    nominal eq. 25 knowing ``theta``. Not given, chosen here: ``K``, ``K_b``, ``k_CL``,
    ``Delta t``, ``T_s``, ``theta_hat_0`` and ``x(0)``.
    """

    theta_true: tuple[float, float, float, float] = (5.0, 10.0, 15.0, 20.0)
    c: float = 5.0
    theta_bar: float = 43.0
    vartheta_bar: float = 22.0
    tracking_gain: float = 5.0
    barrier_gain: float = 200.0
    icl_gain: float = 0.05
    icl_rate: float | None = None  # [1/s] scale-free gain instead of icl_gain (see EstimatorSettings)
    window: float = 0.25
    sample_period: float = 0.05
    theta_hat_0: tuple[float, float, float, float] = (10.0, 10.0, 10.0, 10.0)
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)
    initial_q: tuple[float, float] = (0.0, 0.0)
    reference_radii: tuple[float, float] = (2.0, 1.0)  # x_d = 0.27 t [a cos(t + phase), b sin(t + phase)]
    reference_phase: float = 0.0  # [rad] (campaigns randomize it and the radii' scale)
    dt: float = 0.001


def paper_example(
    mode: str | Mode = Mode.ICL,
    config: PaperExampleConfig = PaperExampleConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = True,
) -> Scenario:
    """Build the paper's example. The nominal controller knows theta (as in the paper) unless told otherwise."""
    mode = Mode.parse(mode)
    theta_true = np.asarray(config.theta_true, dtype=float)
    theta_set = Ball(config.theta_bar, dim=4)
    theta_hat_0 = np.asarray(config.theta_hat_0, dtype=float)
    if not theta_set.contains(theta_true):
        raise ConfigurationError(f"theta_true={theta_true.tolist()} has norm above theta_bar={config.theta_bar}")
    if theta_hat_0.shape == (4,) and np.linalg.norm(theta_hat_0 - theta_true) > config.vartheta_bar:
        raise ConfigurationError(
            f"theta_hat_0={theta_hat_0.tolist()} is {np.linalg.norm(theta_hat_0 - theta_true):.4g} from the true "
            f"parameters, more than vartheta_bar={config.vartheta_bar}: Assumption 1 needs theta_hat_0 in Theta "
            "(within vartheta_bar of every member)"
        )
    plant = EulerPlant(PAPER_MODEL, theta_true, config.dt)
    dynamics = RegressorDynamics(PAPER_MODEL, config.dt)
    c = config.c
    barriers = BarrierSet(
        barriers=[
            HalfPlane.from_coefficients([1.0, 1.0], -c, name="B1", normalize=False),
            HalfPlane.from_coefficients([-1.0, 1.0], -c, name="B2", normalize=False),
            Parabola(c, name="B3"),
        ],
        gamma=Cubic(config.barrier_gain),
    )
    reference = EllipticSpiral(radii=config.reference_radii, omega=1.0, growth=0.27, phase=config.reference_phase)
    controller = FirstOrderTracking(reference, config.tracking_gain)
    plant.reset(np.asarray(config.initial_q, dtype=float))
    settings = EstimatorSettings(
        window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate,
        theta_hat_0=tuple(float(v) for v in theta_hat_0), vartheta_bar=config.vartheta_bar, self_check=config.self_check,
    )
    loop = closed_loop(
        plant, dynamics, [barriers], controller, theta_set, theta_true,
        mode=mode, estimator=settings, solver=solver, nominal_knows_truth=nominal_knows_truth, icl_bound=config.icl_bound,
    )
    drawing = Drawing(
        lower=np.array([-1.4 * c, -1.4 * c]), upper=np.array([1.4 * c, 1.4 * c]),
        reference_path=reference.path(30.0, 3000), axis_names=("x_1", "x_2"),
    )
    return Scenario(
        name="paper_example", mode=mode, loop=loop, theta_true=theta_true, drawing=drawing,
        parameters={**asdict(config), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )
