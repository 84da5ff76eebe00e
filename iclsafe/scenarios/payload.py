"""The 7-joint arm carrying an unknown payload: its mass, centre of mass and inertia learnt with a certificate."""

from __future__ import annotations

import argparse
import copy
import math
import itertools
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..dynamics import PayloadSet, body_parameters, payload_box, set_body_parameters
from ..dynamics.body_inertia import INERTIAL_NAMES
from ..episode import EpisodeSpec
from ..exceptions import ConfigurationError
from ..filter import DEFAULT_SOLVER, Mode
from ..parameters import Box, ParameterSet
from ..simulation import TruthChange
from .entry import KNOWS_TRUTH_HELP, ReadyMade, nominal_knows_truth_flag, scale_free_overrides
from .assembly import FilterSettings
from .mujoco_scenario import ModelSpec, mujoco_scenario
from .panda import DEFAULT_MODEL, DRAWING, PandaConfig, PandaRandomizer, barrier_sets, controller, estimator_settings
from .randomizer import scaled_gain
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
    the wrist it hangs from, on +-12 N m. Measured (on the arm adapted to torque motors, before it carried its
    servos): with the arm's gains (5) and 2 s ramp, icl found no input on 279 of its first 1.5 s's steps; with gains 10 and a 4 s ramp none in 30 s at the default payload, but in a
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
        "payload",
        ModelSpec(
            model, config.uncertain_joints, initial_q=config.initial_q, uncertain_bodies={config.body: "full"},
            inertia_floor=np.concatenate([own, np.zeros(k)]),
            payload=PayloadSet(config.body, own, config.payload_mass_range, config.payload_com_lower, config.payload_com_upper,
                               config.payload_max_moment),
        ),
        lambda m: barrier_sets(m, config), controller(config),
        Box(np.concatenate([lower, np.zeros(k)]), np.concatenate([upper, np.full(k, config.damping_upper)])),
        mode=mode, estimator=replace(estimator_settings(config), data_tolerance=config.data_tolerance),
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound, guard_changes=config.guard_changes, input_weight=config.input_weight),
        nominal_knows_truth=nominal_knows_truth, drawing=DRAWING,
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


class PayloadRandomizer(PandaRandomizer):
    """The payload scenario: a physically consistent truth (a payload of mass ``m`` in the config's range, its centre
    of mass ``c`` in the config's box, its moments ``m`` times the config's per kilogram, and the three dampings in
    ``[0, damping_upper]``), the corners of that seven-number box first (mass, centre, dampings: 128 of them), then
    uniform draws; the estimate uniform in Theta (the ten-parameter box, where it need not be consistent); the start
    and the reference as for the 7-joint arm."""

    name = "payload"
    check_duration = 0.5
    """[s] The robust start check is shorter than the arm's 1 s: before the filter's cutting planes (step 4), over the
    whole ten-parameter box the robust rows of the default start found no input on 9 steps after 0.98 s, while icl's
    data have narrowed the mass to a third of its range by 0.6 s. ``iclsafe check payload`` now passes the whole 1 s;
    0.5 s is kept so that a seed draws the episodes the README's campaign measured."""

    def __init__(self, config: PayloadConfig = PayloadConfig(), model: str | Path = DEFAULT_MODEL) -> None:
        super().__init__(config, model)
        self.config: PayloadConfig = config
        heaviest = moments_for(config, config.payload_mass_range[1])
        if not all(0.0 <= x <= config.payload_max_moment for x in heaviest):
            raise ConfigurationError(
                f"the heaviest payload's moments {heaviest} (the config's per kilogram) exceed payload_max_moment="
                f"{config.payload_max_moment} kg m^2: the truth would leave Theta"
            )
        self._arm = mjcf.load_model(model)
        self._own = body_parameters(self._arm, config.body)
        k = len(config.uncertain_joints)
        lower, upper = payload_box(
            self._arm, config.body, config.payload_mass_range, config.payload_com_lower, config.payload_com_upper,
            max_moment=config.payload_max_moment,
        )
        self._theta = Box(np.concatenate([lower, np.zeros(k)]), np.concatenate([upper, np.full(k, config.damping_upper)]))
        self._physical = (
            np.array([config.payload_mass_range[0], *config.payload_com_lower, *np.zeros(k)]),
            np.array([config.payload_mass_range[1], *config.payload_com_upper, *np.full(k, config.damping_upper)]),
        )

    def parameter_set(self) -> ParameterSet:
        return self._theta

    def _theta_of(self, physical: NDArray[np.float64]) -> NDArray[np.float64]:
        """``theta`` of ``[m, cx, cy, cz, d...]``: the body with that payload, then the dampings."""
        m, com = float(physical[0]), physical[1:4]
        pi = self._own + payload_parameters(m, (float(com[0]), float(com[1]), float(com[2])), moments_for(self.config, m))
        return np.concatenate([pi, physical[4:]])

    def corners(self) -> list[NDArray[np.float64]]:
        lo, hi = self._physical
        return [self._theta_of(np.where(np.array(bits[::-1], dtype=bool), hi, lo)) for bits in itertools.product((0, 1), repeat=lo.size)]

    def sample_theta(self, rng: np.random.Generator) -> NDArray[np.float64]:
        return self._theta_of(rng.uniform(*self._physical))

    def sample_theta_hat_0(self, rng: np.random.Generator, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        return rng.uniform(self._theta.lower, self._theta.upper)

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        theta = np.asarray(episode.theta_true, dtype=float)
        m = float(np.clip(theta[0] - self._own[0], *cfg.payload_mass_range))  # (a corner comes back off by round-off)
        com = (theta[1:4] - self._own[1:4]) / m if m > 0.0 else np.asarray(cfg.com, dtype=float)
        com = np.clip(com, cfg.payload_com_lower, cfg.payload_com_upper)
        c = (float(x) for x in com)
        config = replace(
            cfg,
            mass=m, com=(next(c), next(c), next(c)), moments=moments_for(cfg, m),
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            **scaled_gain(cfg, episode),
        )
        model = copy.deepcopy(self._arm)
        model.dof_damping[mjcf.uncertain_dofs(model, cfg.uncertain_joints)] = theta[10:]
        return payload(model, mode=mode, config=config, solver=solver)


def _parse_payload(text: str, form: str, example: str) -> list[float]:
    """The numbers of ``MASS@X,Y,Z`` (or ``T:MASS@X,Y,Z``), or an argparse error naming the form."""
    try:
        head, where = text.split("@", 1)
        numbers = [float(x) for x in head.split(":")] + [float(x) for x in where.split(",")]
    except ValueError:
        numbers = []
    if len(numbers) != form.count(",") + form.count(":") + 2 or not all(map(math.isfinite, numbers)):
        raise argparse.ArgumentTypeError(f"payload {text!r} is not of the form {form} (e.g. {example})")
    return numbers


def _payload(text: str) -> tuple[float, tuple[float, float, float]]:
    """``MASS@X,Y,Z`` -> ``(MASS, (X, Y, Z))``."""
    m, x, y, z = _parse_payload(text, "MASS@X,Y,Z", "0.5@0.02,-0.01,0.13")
    return m, (x, y, z)


def _payload_change(text: str) -> tuple[float, float, tuple[float, float, float]]:
    """``T:MASS@X,Y,Z`` -> ``(T, MASS, (X, Y, Z))``."""
    t, m, x, y, z = _parse_payload(text, "T:MASS@X,Y,Z", "15:2.5@0.02,0.04,0.13")
    return t, m, (x, y, z)


def _arguments(parser: argparse.ArgumentParser) -> None:
    nominal_knows_truth_flag(KNOWS_TRUTH_HELP)(parser)
    parser.add_argument(
        "--payload", metavar="MASS@X,Y,Z", type=_payload,
        help="the payload the arm carries: MASS kg with its centre of mass at (X, Y, Z) m in the last link's frame, "
        "its moments those of the default payload per kilogram (default 1.5@0.02,-0.01,0.13)",
    )
    parser.add_argument(
        "--payload-change", metavar="T:MASS@X,Y,Z", type=_payload_change, action="append", default=[],
        help="replace the payload at T seconds by MASS kg with its centre of mass at (X, Y, Z) m in the last link's frame; "
        "repeatable: every change applies, each at its own time (two at the same time are refused)",
    )
    parser.add_argument(
        "--guard-changes", action="store_true",
        help="keep every barrier also on the step where the payload changes unannounced (the filter then keeps "
        "a little farther from its barriers: README, 'An unknown payload')",
    )


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = scale_free_overrides(args)
    if args.payload is not None:
        overrides["mass"], overrides["com"] = args.payload
        overrides["moments"] = moments_for(PayloadConfig(), args.payload[0])
    if args.guard_changes:
        overrides["guard_changes"] = True
    config = replace(PayloadConfig(), **overrides)
    if args.payload_change and not getattr(args, "payload_changes_added", False):  # (once: build runs per mode)
        times = [time for time, _, _ in args.payload_change]
        twice = sorted({t for t in times if times.count(t) > 1})
        if twice:
            raise ConfigurationError(
                f"--payload-change is given twice for t={twice[0]:g} s; give one payload per time (the changes apply in time order)"
            )
        model = mjcf.load_model(args.model)
        for time, mass, com in args.payload_change:
            args.change = [*args.change, *payload_change(config, time, mass, com, model=model)]
        args.payload_changes_added = True
    return payload(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


ENTRY = ReadyMade(
    "payload",
    "The 7-joint arm carrying an unknown payload (0-3 kg, centre of mass in a 10 cm box): the ten inertial "
    "parameters of its last link and three dampings learnt under the ICL safety filter.",
    _build, PayloadRandomizer, 30.0, str(DEFAULT_MODEL), _arguments,
)
"""``iclsafe run payload`` (and ``check``, ``campaign``), ``demos/payload.py``."""
