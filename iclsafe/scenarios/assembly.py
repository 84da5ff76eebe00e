"""Wiring a plant and its model into a closed loop: estimator, filter, loop, in one place."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..filter import DEFAULT_SOLVER
from ..barriers import BarrierSet
from ..control import NominalController
from ..dynamics import Dynamics
from ..dynamics.mujoco_state import MujocoState
from ..estimator import ICLEstimator
from ..exceptions import ConfigurationError
from ..filter import FilterTuning, Mode, SafetyFilter, available_backends
from ..filter.tuning import RELAX_RADIUS
from ..parameters import ParameterSet
from ..plants import Plant
from ..simulation import ClosedLoop

MUJOCO_RELAX_RADIUS = 1.0
"""The safety filter's ``relax_radius`` for a MuJoCo model: an infeasible step's input is at most ``1 + ||u_nom||_inf``
from the nominal in every actuator without a ctrlrange (at most about twice the nominal's largest entry), where the
filter's general default (10) let an arm's motors reach 455 N m on an infeasible step."""


@dataclass(frozen=True)
class EstimatorSettings:
    """ICL settings (see :class:`~iclsafe.estimator.ICLEstimator`).

    Attributes:
        window: ``Delta t`` [s].
        sample_period: ``T_s`` [s].
        gain: ``k_CL`` (ignored when ``rate`` is given).
        rate: Scale-free gain [1/s], ``k_CL = rate N / lambda_max(S)`` (see :class:`~iclsafe.estimator.ICLEstimator`).
        theta_hat_0: Initial estimate; ``None`` for the centre of ``Theta``.
        vartheta_bar: Initial certificate; ``None`` for the diameter of ``Theta``.
        data_tolerance: Relative accuracy of each data increment.
        self_check: Check every increment against the certificate; restart it when found false.
    """

    window: float = 0.1
    sample_period: float = 0.05
    gain: float = 1.0
    rate: float | None = None
    theta_hat_0: Sequence[float] | None = None
    vartheta_bar: float | None = None
    data_tolerance: float = 1e-10
    self_check: bool = True


@dataclass(frozen=True)
class FilterSettings:
    """A scenario's safety-filter settings (see :class:`~iclsafe.filter.SafetyFilter`).

    Attributes:
        solver: The QP solver's name (:func:`~iclsafe.filter.available_backends`).
        icl_bound: ``"transported"`` or ``"paper"`` (eq. 17).
        guard_changes: Keep every barrier for one step if the truth changes unannounced to anything in ``Theta``.
        input_weight: The QP metric's weight per actuator, shape ``(m,)``; ``None``: all ones
            (:func:`~iclsafe.scenarios.mujoco_scenario` also takes ``"inertia"``).
    """

    solver: str = DEFAULT_SOLVER
    icl_bound: str = "transported"
    guard_changes: bool = False
    input_weight: ArrayLike | str | None = None


def check_solver(solver: object) -> str:
    """``solver`` if it is a non-empty string naming a QP solver (the back end checks the name itself).

    Raises:
        ConfigurationError: Not a string, or empty; lists the valid names.
    """
    if not isinstance(solver, str) or not solver.strip():
        raise ConfigurationError(f"solver must be the name of a QP solver, got {solver!r}; valid: {available_backends()}")
    return solver


def check_estimator_settings(settings: object) -> "EstimatorSettings":
    """``settings`` if it is an :class:`EstimatorSettings` (its values are checked by the estimator)."""
    if not isinstance(settings, EstimatorSettings):
        raise ConfigurationError(f"estimator must be an EstimatorSettings, got {type(settings).__name__} {settings!r}")
    return settings


def closed_loop(
    plant: Plant,
    dynamics: Dynamics,
    barrier_sets: Sequence[BarrierSet],
    controller: NominalController,
    parameter_set: ParameterSet,
    theta_true: NDArray[np.float64],
    *,
    mode: Mode,
    estimator: EstimatorSettings,
    filter_settings: FilterSettings = FilterSettings(),
    nominal_knows_truth: bool = False,
) -> ClosedLoop:
    """The ICL estimator, the safety filter in ``mode`` (with ``filter_settings``) and the loop around ``plant``.

    ``theta_true`` is used only by the ``oracle`` filter and by a nominal controller
    that is told the truth (``nominal_knows_truth``).

    Raises:
        ConfigurationError: A setting is invalid (e.g. ``solver`` not a string: the message lists the valid ones).
    """
    if not isinstance(filter_settings, FilterSettings):
        raise ConfigurationError(f"filter_settings must be a FilterSettings, got {type(filter_settings).__name__} {filter_settings!r}")
    solver = check_solver(filter_settings.solver)
    check_estimator_settings(estimator)
    theta_hat_0 = parameter_set.center if estimator.theta_hat_0 is None else np.asarray(estimator.theta_hat_0, dtype=float)
    icl = ICLEstimator(
        n_equations=dynamics.n_equations,
        dt=dynamics.dt,
        window=estimator.window,
        sample_period=estimator.sample_period,
        gain=None if estimator.rate is not None else estimator.gain,
        rate=estimator.rate,
        theta_hat_0=theta_hat_0,
        parameter_set=parameter_set,
        vartheta_bar=estimator.vartheta_bar,
        data_tolerance=estimator.data_tolerance,
        theta_names=dynamics.theta_names,
        self_check=estimator.self_check,
    )
    safety_filter = SafetyFilter(
        parameter_set, dynamics.u_lower, dynamics.u_upper, mode=mode,
        theta_true=theta_true if mode is Mode.ORACLE else None, solver=solver, icl_bound=filter_settings.icl_bound,
        guard_changes=filter_settings.guard_changes, input_weight=filter_settings.input_weight, tuning=FilterTuning(relax_radius=MUJOCO_RELAX_RADIUS if isinstance(dynamics, MujocoState) else RELAX_RADIUS),
    )
    return ClosedLoop(
        plant, dynamics, barrier_sets, controller, icl, safety_filter,
        nominal_theta=theta_true if nominal_knows_truth else None,
    )
