"""The seed paper's Section VI example (eq. 24-26), through the same estimator and filter."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from dataclasses import asdict, dataclass, replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet, Cubic, HalfPlane, Parabola
from ..control import EllipticSpiral, FirstOrderTracking
from .._jit import jit
from ..dynamics import RegressorDynamics, RegressorModel
from ..dynamics.compiled_regressor import register_regressor
from ..episode import EpisodeSpec
from ..exceptions import ConfigurationError
from ..filter import DEFAULT_SOLVER, Mode
from ..parameters import Ball, ParameterSet
from ..plants import EulerPlant
from .assembly import EstimatorSettings, FilterSettings, closed_loop
from .entry import ReadyMade, config_overrides
from .randomizer import ScenarioRandomizer, episode_overrides
from .scenario import Drawing, RunResult, Scenario


class PaperRegressor(NamedTuple):
    """The compiled form of :func:`paper_regressor` (:mod:`iclsafe.dynamics.compiled_regressor`; no constants)."""


@jit
def paper_regressor_into(form, x, t, Y):  # type: ignore[no-untyped-def]
    """``Y(x, t)`` of eq. 24 into ``Y`` ``(2, 4)``: ``[[x1^2, sin x2, 0, 0], [0, x2 sin t, x1, x1 x2]]``."""
    x1, x2 = x[0], x[1]
    Y[0, 0], Y[0, 1], Y[0, 2], Y[0, 3] = x1 * x1, math.sin(x2), 0.0, 0.0
    Y[1, 0], Y[1, 1], Y[1, 2], Y[1, 3] = 0.0, x2 * math.sin(t), x1, x1 * x2


register_regressor(PaperRegressor, paper_regressor_into)


def paper_regressor(x: NDArray[np.float64], t: float) -> NDArray[np.float64]:
    """``Y(x, t)`` of eq. 24, shape ``(2, 4)`` (:func:`paper_regressor_into`)."""
    Y = np.empty((2, 4))
    paper_regressor_into(PaperRegressor(), np.ascontiguousarray(x, dtype=float), float(t), Y)
    return Y


PAPER_MODEL = RegressorModel(paper_regressor, np.eye(2), n_states=2, n_inputs=2, n_theta=4, compiled=PaperRegressor())  # g = I (eq. 24)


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
        mode=mode, estimator=settings, nominal_knows_truth=nominal_knows_truth,
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound),
    )
    drawing = Drawing(
        lower=np.array([-1.4 * c, -1.4 * c]), upper=np.array([1.4 * c, 1.4 * c]),
        reference_path=reference.path(30.0, 3000), axis_names=("x_1", "x_2"),
    )
    return Scenario(
        name="paper_example", mode=mode, loop=loop, theta_true=theta_true, drawing=drawing,
        parameters={**asdict(config), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


class PaperExampleRandomizer(ScenarioRandomizer):
    """The paper example: the truth uniform in the paper's ball ``||theta|| <= 43``; ``theta_hat_0`` uniform in
    that ball within ``vartheta_bar = 22`` of the truth (Assumption 1: the initial error is at most
    ``vartheta_bar``); a start in ``[-c, c]^2`` with every ``B_i < -0.05``; the spiral's phase and radii
    (x0.8 .. x1.2); optionally ``k_CL``. The nominal controller knows ``theta``, as in the paper."""

    name = "paper_example"
    margin = 0.05  # [-] (the paper's raw barrier values)

    def __init__(self, config: PaperExampleConfig = PaperExampleConfig()) -> None:
        self.config = config

    def parameter_set(self) -> ParameterSet:
        return Ball(self.config.theta_bar, dim=4)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = self.config.c
        return np.array([-c, -c]), np.array([c, c])

    def sample_theta_hat_0(self, rng: np.random.Generator, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """Uniform in ``Theta`` intersected with the ball of radius ``vartheta_bar`` around the truth (by rejection)."""
        theta = self.parameter_set()
        radius = self.config.vartheta_bar
        for _ in range(self.max_tries):
            direction = rng.standard_normal(theta_true.size)
            direction /= np.linalg.norm(direction)
            candidate = theta_true + radius * rng.uniform() ** (1.0 / theta_true.size) * direction
            if theta.contains(candidate):
                return candidate
        raise ConfigurationError(f"no theta_hat_0 in Theta within {radius:g} of {theta_true.tolist()} in {self.max_tries} draws")

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **{**episode_overrides(cfg, episode), "theta_true": tuple(episode.theta_true)})
        return paper_example(mode, config, solver=solver)


TIMES_OF_INTEREST = (7.3, 10.4, 14.0)
"""[s] The times the paper's figures mark."""
PAPER_EARLY, PAPER_LATE = -1.18, -0.014
"""The paper's headline numbers: max B over t < 7.3 s and over t >= 10.4 s."""
_built: dict[str, Scenario] = {}


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PaperExampleConfig(), **config_overrides(args))
    scenario = paper_example(mode, config, solver=args.solver, nominal_knows_truth=not args.nominal_uses_estimate)
    _built[mode] = scenario
    return scenario


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--figures", metavar="DIR", help="write Fig. 1 and Fig. 2 (and, with --compare, a comparison) as PNGs here")
    parser.add_argument(
        "--nominal-uses-estimate", action="store_true",
        help="the nominal controller uses theta_hat instead of the true theta (the paper gives it the truth)",
    )


def paper_headline(result: RunResult) -> tuple[float | None, float | None]:
    """max B over t < 7.3 s and over t >= 10.4 s (the paper's B_1 and B_2 of Section VI).

    From the summary's 0.1 s series: 7.3 s and 10.4 s are bin edges, so this is the max over
    exactly those steps, and it needs no trace in memory.
    """
    return result.summary.peak_between(0.0, 7.3), result.summary.peak_between(10.4)


def _after_run(args: argparse.Namespace, results: dict[str, RunResult]) -> None:
    print()
    print(f"paper's headline   max B, t < 7.3 s      max B, t >= 10.4 s   (paper: {PAPER_EARLY}, {PAPER_LATE})")
    for mode, result in results.items():
        early, late = (float("nan") if x is None else x for x in paper_headline(result))
        print(f"  {mode:8s}         {early:12.5g}          {late:12.5g}")
    if args.figures:
        from ..figures import compare_modes, phase_portrait, time_series

        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        for mode, result in results.items():
            scenario = _built[mode]
            phase_portrait(scenario, result, out / f"paper_fig1_{mode}.png", times=TIMES_OF_INTEREST)
            time_series(scenario, result, out / f"paper_fig2_{mode}.png", times=TIMES_OF_INTEREST)
        if len(results) > 1:
            compare_modes(results, out / "paper_compare.png", times=TIMES_OF_INTEREST, title="paper example: filter modes")
        print(f"figures written to {out}/")


ENTRY = ReadyMade(
    "paper_example",
    "The seed paper's Section VI example (eq. 24-26) through the iclsafe estimator and filter.",
    _build, PaperExampleRandomizer, 30.0, None, _arguments, _after_run,
    keep_trace=lambda args: bool(args.figures),  # the figures need every step; the rest streams
)
"""``iclsafe run paper_example`` (and ``check``, ``campaign``), ``demos/paper_example.py``."""
