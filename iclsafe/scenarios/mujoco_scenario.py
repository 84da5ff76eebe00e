"""Build a scenario from any supported MJCF model."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import mjcf
from ..barriers import BarrierSet
from ..control import NominalController
from ..dynamics import Dynamics, EulerLagrangeDynamics, PayloadSet, RigidBodyDynamics
from ..exceptions import ConfigurationError
from ..filter import Mode
from ..parameters import ParameterSet
from ..plants import MujocoPlant
from .assembly import EstimatorSettings, FilterSettings, check_estimator_settings, check_solver, closed_loop
from .scenario import Drawing, Scenario


def _finite_vector(values: ArrayLike, name: str) -> np.ndarray:
    """``values`` as a finite float vector, or a one-line ConfigurationError naming them."""
    try:
        out = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a sequence of numbers, got {values!r}") from None
    if out.ndim != 1 or out.size == 0:
        raise ConfigurationError(f"{name} must be a non-empty vector, got {values!r}")
    if not np.isfinite(out).all():
        raise ConfigurationError(f"{name} must be finite, got {out.tolist()}")
    return out


@dataclass(frozen=True)
class ModelSpec:
    """A MuJoCo model for :func:`mujoco_scenario`: the model, what is unknown about it, and where it starts.

    Attributes:
        model: Compiled model or MJCF path; it is the truth the plant simulates.
        uncertain_joints: Joints whose damping is a parameter.
        initial_q: Start configuration, shape ``(nq,)``.
        initial_v: Start velocity, shape ``(nv,)``; ``None``: at rest.
        uncertain_bodies: Bodies whose inertial parameters are unknown, ``{body: "mass" | "mass+com" | "full"}``
            (:class:`~iclsafe.dynamics.RigidBodyDynamics`; theta is their parameters, then the dampings). ``None``:
            the total mass is unknown (:class:`~iclsafe.dynamics.EulerLagrangeDynamics`).
        inertia_floor: With ``uncertain_bodies``: parameters whose effective inertia the truth's is never below
            (:class:`~iclsafe.dynamics.RigidBodyDynamics`).
        payload: With one ``"full"`` body: its consistent payloads (:class:`~iclsafe.dynamics.PayloadSet`), for the
            box rows over them.
    """

    model: mujoco.MjModel | str | Path
    uncertain_joints: Sequence[str]
    initial_q: ArrayLike
    initial_v: ArrayLike | None = None
    uncertain_bodies: Mapping[str, str] | None = None
    inertia_floor: ArrayLike | None = None
    payload: PayloadSet | None = None


def mujoco_scenario(
    name: str,
    spec: ModelSpec,
    barrier_sets: Callable[[mujoco.MjModel], Sequence[BarrierSet]] | Sequence[BarrierSet],
    controller: NominalController,
    parameter_set: ParameterSet,
    *,
    mode: str | Mode = Mode.ICL,
    estimator: EstimatorSettings = EstimatorSettings(),
    filter_settings: FilterSettings = FilterSettings(),
    nominal_knows_truth: bool = False,
    drawing: Drawing | None = None,
    parameters: dict[str, Any] | None = None,
) -> Scenario:
    """A :class:`Scenario` for an MJCF model under the ICL safety filter.

    Args:
        name: Scenario name (goes into the summary).
        spec: The model, its unknowns and its start state (:class:`ModelSpec`).
        barrier_sets: The safe set, or a function of the compiled model that builds it
            (e.g. to read joint ranges with :func:`~iclsafe.barriers.joint_limit_barriers`).
        controller: Nominal controller.
        parameter_set: ``Theta`` (must contain the model's true parameters).
        mode: ``icl``, ``robust`` or ``oracle``.
        estimator: ICL settings.
        filter_settings: The safety filter's settings (:class:`~iclsafe.scenarios.FilterSettings`: the QP solver,
            ``icl_bound``, ``guard_changes`` and ``input_weight``). Here ``input_weight`` may also be ``"inertia"``:
            each actuator weighted by the acceleration it gives its own joint (:func:`~iclsafe.mjcf.response_weight`
            of the dynamics form's effective inertia at ``initial_q`` and the centre of ``Theta``, never the truth's;
            for arms whose joints differ widely in inertia).
        nominal_knows_truth: The nominal controller uses the true parameters.
        drawing: How to draw the recording's planar view (default: none).
        parameters: Settings to report.

    Raises:
        ModelError: The model cannot be served (see :func:`iclsafe.mjcf.check_supported`).
        ConfigurationError: A setting is invalid (the solver, a non-finite or wrongly shaped
            initial state, ...) or the true parameters lie outside ``Theta``.
    """
    if not isinstance(spec, ModelSpec):
        raise ConfigurationError(f"spec must be a ModelSpec (the model, its unknowns and its start), got {type(spec).__name__} {spec!r}")
    if not isinstance(filter_settings, FilterSettings):
        raise ConfigurationError(f"filter_settings must be a FilterSettings, got {type(filter_settings).__name__} {filter_settings!r}")
    model, uncertain_joints, uncertain_bodies = spec.model, spec.uncertain_joints, spec.uncertain_bodies
    initial_q, initial_v, solver = spec.initial_q, spec.initial_v, filter_settings.solver
    mode = Mode.parse(mode)
    check_solver(solver)
    check_estimator_settings(estimator)
    q0 = _finite_vector(initial_q, "initial_q")
    v0 = None if initial_v is None else _finite_vector(initial_v, "initial_v")
    if not isinstance(model, mujoco.MjModel):
        model = mjcf.load_model(model)
    plant = MujocoPlant(model, uncertain_joints, uncertain_bodies)
    dynamics: Dynamics
    if uncertain_bodies:
        dynamics = RigidBodyDynamics(model, uncertain_bodies, uncertain_joints, inertia_floor=spec.inertia_floor, payload=spec.payload)
    else:
        dynamics = EulerLagrangeDynamics(model, uncertain_joints)
    theta_true = plant.true_theta()
    if parameter_set.dim != dynamics.n_theta:
        raise ConfigurationError(
            f"Theta has {parameter_set.dim} dimensions but the model has {dynamics.n_theta} parameters {list(dynamics.theta_names)}"
        )
    if not parameter_set.contains(theta_true):
        raise ConfigurationError(
            f"the model's true parameters {dict(zip(dynamics.theta_names, theta_true.tolist()))} lie outside "
            f"Theta={parameter_set.describe()}; the guarantees need them inside (widen Theta)"
        )
    sets = list(barrier_sets(model) if callable(barrier_sets) else barrier_sets)
    if q0.shape != (model.nq,):
        raise ConfigurationError(
            f"initial_q has {q0.size} values {q0.tolist()} but the model has nq={model.nq} "
            f"(joints {[model.joint(j).name for j in range(model.njnt)]})"
        )
    if v0 is None:
        v0 = np.zeros(model.nv)
    elif v0.shape != (model.nv,):
        raise ConfigurationError(f"initial_v has {v0.size} values {v0.tolist()} but the model has nv={model.nv}")
    plant.reset(q0, v0)
    loop = closed_loop(
        plant, dynamics, sets, controller, parameter_set, theta_true,
        mode=mode, estimator=estimator, nominal_knows_truth=nominal_knows_truth,
        filter_settings=replace(filter_settings, input_weight=_filter_weight(filter_settings.input_weight, dynamics, parameter_set.center, q0)),
    )
    return Scenario(
        name=name, mode=mode, loop=loop, theta_true=theta_true,
        drawing=drawing or Drawing(lower=np.array([-1.0, -1.0]), upper=np.array([1.0, 1.0])),
        parameters=dict(parameters or {}),
    )


def _filter_weight(
    weight: ArrayLike | str | None, dynamics: Dynamics, theta: NDArray[np.float64], q0: NDArray[np.float64],
) -> ArrayLike | None:
    """``mujoco_scenario``'s ``input_weight`` as the filter takes it: ``"inertia"`` from the dynamics form's own
    effective inertia at ``q0`` (at rest) and ``theta`` (the centre of ``Theta``), so that the truth never enters it.

    Raises:
        ConfigurationError: A string other than ``"inertia"``.
    """
    if isinstance(weight, str):
        if weight != "inertia":
            raise ConfigurationError(f"input_weight {weight!r} is not a known metric; valid: 'inertia', None or one number per actuator")
        assert isinstance(dynamics, (EulerLagrangeDynamics, RigidBodyDynamics))
        dynamics.update(q0, np.zeros(dynamics.model.nv), 0.0)
        return mjcf.response_weight(dynamics.effective_inertia(theta), dynamics.B, dynamics.input_names)
    return weight
