"""The 7-joint arm carrying an unknown payload: its mass, centre of mass and inertia learnt with a certificate."""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from ..dynamics import PayloadSet, body_parameters, payload_box, set_body_parameters
from ..dynamics.body_inertia import INERTIAL_NAMES
from ..exceptions import ConfigurationError
from ..filter import DEFAULT_SOLVER, Mode
from ..parameters import Box
from ..simulation import TruthChange
from .mujoco_scenario import mujoco_scenario
from .panda import DEFAULT_MODEL, DRAWING, PandaConfig, barrier_sets, controller, estimator_settings
from .scenario import Scenario, model_label


@dataclass(frozen=True)
class PayloadConfig(PandaConfig):
    """The 7-joint arm scenario (:class:`PandaConfig`: barriers, reference, gains) with a payload in the hand.

    Unknown: the ten inertial parameters of ``body`` (the last link, which carries the hand) with its payload, and
    the dampings of ``uncertain_joints``. Theta is the box of :func:`~iclsafe.dynamics.payload_box`: a payload of
    ``payload_mass`` kg whose centre of mass lies in ``[payload_com_lower, payload_com_upper]`` (the body frame, m)
    and whose principal moments are at most ``payload_max_moment`` kg m^2; dampings in ``[0, damping_upper]``. The
    truth: the payload ``mass``, at ``com`` (a point mass there plus ``moments`` about it).

    Gains and reference differ from :class:`PandaConfig`'s. Until the data pin the payload down (the certificate
    takes a few seconds of motion) the rows must hold for every payload of the box, and a 3 kg load is as heavy as
    the wrist it hangs from, on motors of +-12 N m. Measured: with the arm's gains (5) and 2 s ramp, icl found no input
    on 279 of its first 1.5 s's steps; with gains 10 and a 4 s ramp none in 30 s at the default payload, but in a
    campaign the oracle itself met states no torque could rescue with 3 kg at the far corners of the box (episodes 1,
    3, 5 of seed 0). At half the arm's reference speeds and an 8 s ramp, gains 15 (and 12) still left episode 17 (3
    kg at a far corner) without an input for the oracle at 20.16 s; gains 10 brake early enough for it, and with the
    rows' midpoint bound and the filter's search of step 4 the wide certificate of the first seconds finds inputs
    too (episodes 0-11, 17 and 33 kept every barrier with no infeasible step, in icl and oracle). The nominal's
    position error is clipped at ``error_limit`` = 0.2 rad: unclipped, in episodes 19 and 42 the filter held the arm
    back while the reference ran on, and when the barriers let go the nominal pulled the joints towards it at up to 13
    rad/s (joint 3 from 0.4 to 10.8 rad/s in 0.4 s), where no torque could brake at the table and two joint limits at
    once (the oracle found no input either); clipped, it returns at about ``kp 0.2 / kd`` = 1 rad/s. And the
    reference stays inside the joint ranges (the arm's reaches past every limit): with the 3.7 kg link pinned at joint
    2's and joint 6's upper limits by the reference, the table left only the wrist to lift the hand, and episodes 4 and
    5 spun joints 5 and 7 to 7 rad/s at full torque and found no input at 25.6 s, the oracle too. The joint limits stay
    barriers (the filter's own motion can reach them); the reference now crosses only the table and the sphere.
    """

    task_gamma: float = 10.0
    task_lift: float = 10.0
    joint_gamma: float = 10.0
    joint_lift: float = 10.0
    # every joint's sinusoid stays 0.1 rad inside its joint-limit barrier at the campaigns' largest size (x1.2)
    reference_amplitude: tuple[float, ...] = (2.289, 1.343, 2.289, 1.125, 2.289, 1.198, 1.635)
    reference_omega: tuple[float, ...] = (0.25, 0.35, 0.225, 0.4, 0.3, 0.35, 0.3)  # half the arm's
    reference_ramp: float = 8.0
    error_limit: float | None = 0.2
    # the data are exact to 7e-14 of the forces (tests/test_rigid_body.py); the certificate's round-off floor is
    # about data_tolerance * theta_bar * cond(S), and cond(S) is large here (masses of kg beside inertias of 1e-3)
    data_tolerance: float = 1e-12
    # [1/s]: after a payload change (0.5 -> 2.5 kg, 5 cm) the estimate came back to 1e-6 of its error in 12.1 s at
    # 20, 11.1 s at 40, 9.9 s at 80 (the poorly excited inertias set the pace)
    icl_rate: float | None = 80.0

    body: str = "link7"
    payload_mass_range: tuple[float, float] = (0.0, 3.0)
    payload_com_lower: tuple[float, float, float] = (-0.05, -0.05, 0.08)  # a 10 cm box around the hand (z = 0.107)
    payload_com_upper: tuple[float, float, float] = (0.05, 0.05, 0.18)
    payload_max_moment: float = 0.005
    damping_upper: float = 2.0
    mass: float = 1.5
    com: tuple[float, float, float] = (0.02, -0.01, 0.13)
    moments: tuple[float, float, float] = (0.001, 0.001, 0.0005)
    # the filter's guard against a change of the truth it has not seen (SafetyFilter(guard_changes=...)): on for a
    # payload that may be grasped or dropped at any time
    guard_changes: bool = False


def payload_parameters(mass: float, com: tuple[float, float, float], moments: tuple[float, float, float]) -> np.ndarray:
    """The ten parameters of a payload of ``mass`` [kg] at ``com`` [m] with principal ``moments`` [kg m^2] about it
    along the body axes, shape ``(10,)`` (``pi`` of :mod:`iclsafe.dynamics.body_inertia`)."""
    c = np.asarray(com, dtype=float)
    about_origin = np.diag(moments) + mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([mass, *(mass * c), *(about_origin[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))])


def payload(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: PayloadConfig = PayloadConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the payload scenario on an MJCF of the 7-joint arm's structure (the model's ``body`` without payload).

    Raises:
        ConfigurationError: The payload lies outside its declared ranges, or a setting is invalid.
    """
    from .. import mjcf

    model = model_path if isinstance(model_path, mujoco.MjModel) else mjcf.load_model(model_path)
    model = copy.deepcopy(model)  # the payload is written into the plant's model, not the caller's
    own = body_parameters(model, config.body)
    lower, upper = payload_box(
        model, config.body, config.payload_mass_range, config.payload_com_lower, config.payload_com_upper,
        max_moment=config.payload_max_moment,
    )
    _check_payload(config, config.mass, config.com)
    set_body_parameters(model, config.body, own + payload_parameters(config.mass, config.com, config.moments))
    mujoco.mj_setConst(model, mujoco.MjData(model))  # (derived constants: subtree masses, inverse weights)
    k = len(config.uncertain_joints)
    return mujoco_scenario(
        "payload", model, config.uncertain_joints, lambda m: barrier_sets(m, config), controller(config),
        Box(np.concatenate([lower, np.zeros(k)]), np.concatenate([upper, np.full(k, config.damping_upper)])),
        mode=mode, initial_q=config.initial_q, solver=solver,
        estimator=replace(estimator_settings(config), data_tolerance=config.data_tolerance),
        nominal_knows_truth=nominal_knows_truth, icl_bound=config.icl_bound, drawing=DRAWING, input_weight=config.input_weight,
        uncertain_bodies={config.body: "full"}, inertia_floor=np.concatenate([own, np.zeros(k)]), guard_changes=config.guard_changes,
        payload=PayloadSet(config.body, own, config.payload_mass_range, config.payload_com_lower, config.payload_com_upper,
                           config.payload_max_moment),
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


def payload_change(
    config: PayloadConfig, time: float, mass: float, com: tuple[float, float, float],
    moments: tuple[float, float, float] | None = None, *, model: mujoco.MjModel | None = None,
) -> list[TruthChange]:
    """The changes of the truth that replace the payload at ``time`` [s] by ``mass`` [kg] at ``com`` [m] (principal
    ``moments`` about it, default the config's per kilogram: :func:`moments_for`): one
    :class:`~iclsafe.simulation.TruthChange` per parameter of ``config.body``, applied together (``model``: the arm
    without payload, default the shipped one; it must be the scenario's).

    Raises:
        ConfigurationError: The new payload lies outside the config's ranges.
    """
    from .. import mjcf

    moments = moments_for(config, mass) if moments is None else moments
    _check_payload(replace(config, moments=moments), mass, com)
    own = body_parameters(model if model is not None else mjcf.load_model(DEFAULT_MODEL), config.body)
    pi = own + payload_parameters(mass, com, moments)
    names = [f"{config.body}.{name}" for name in INERTIAL_NAMES]
    return [TruthChange(float(time), name, float(value)) for name, value in zip(names, pi)]


def moments_for(config: PayloadConfig, mass: float) -> tuple[float, float, float]:
    """The principal moments of a payload of ``mass`` kg shaped as ``config``'s (its moments per kilogram), kg m^2."""
    scale = mass / config.mass if config.mass > 0.0 else 0.0
    a, b, c = (scale * float(x) for x in config.moments)
    return a, b, c


def _check_payload(config: PayloadConfig, mass: float, com: tuple[float, float, float]) -> None:
    if not (config.payload_mass_range[0] <= mass <= config.payload_mass_range[1]):
        raise ConfigurationError(f"payload mass {mass!r} kg is outside payload_mass_range {config.payload_mass_range}")
    if not (np.less_equal(config.payload_com_lower, com).all() and np.less_equal(com, config.payload_com_upper).all()):
        raise ConfigurationError(
            f"payload centre of mass {tuple(com)} is outside the box [{config.payload_com_lower}, {config.payload_com_upper}]"
        )
    if not all(0.0 <= x <= config.payload_max_moment for x in config.moments):
        raise ConfigurationError(f"payload moments {config.moments} must each be in [0, payload_max_moment={config.payload_max_moment}] kg m^2")
