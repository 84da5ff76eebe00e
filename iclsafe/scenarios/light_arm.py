"""A light, heavily damped three-link arm at a 20 ms step: armature, tendon-driven motors, a spring (issue 8's test model)."""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from .. import mjcf
from ..barriers import BarrierSet, HalfPlane, Linear, SitePosition, joint_limit_barriers
from ..control import ComputedTorque, JointSinusoids
from ..episode import EpisodeSpec
from ..filter import DEFAULT_SOLVER, Mode
from ..parameters import Box
from .assembly import EstimatorSettings, FilterSettings
from .entry import KNOWS_TRUTH_HELP, ReadyMade, nominal_knows_truth_flag, scale_free_overrides
from .mujoco_scenario import ModelSpec, mujoco_scenario
from .mujoco_truth import model_with_truth
from .randomizer import JointRangeRandomizer, scaled_gain
from .scenario import MODELS_DIR, Drawing, Scenario, model_label

DEFAULT_MODEL = MODELS_DIR / "light_arm.xml"


@dataclass(frozen=True)
class LightArmConfig:
    """Gains and settings of the light-arm scenario (units: m, rad, s, kg, N m).

    ``models/light_arm.xml``: 0.29 kg in all, links under 0.2 kg, joint armature (the wrist's
    is 25 times its link's inertia), dampings 0.12 / 0.06 N m s/rad on the shoulder and elbow
    (uncertain) and 0.02 on the wrist (known, with a 0.05 N m/rad spring), shoulder and elbow
    driven through fixed tendons, 20 ms Euler steps with implicit damping. The tip must stay
    above a table (``z >= table_z``) and every joint ``joint_margin`` inside its range; a
    joint-space sinusoid asks for more than both allow.
    """

    uncertain_joints: tuple[str, ...] = ("shoulder", "elbow")
    table_z: float = -0.3
    joint_margin: float = 0.1
    theta_lower: tuple[float, float, float] = (0.25, 0.0, 0.0)
    theta_upper: tuple[float, float, float] = (0.35, 0.2, 0.15)
    gamma_gain: float = 6.0
    lift_gain: float = 6.0
    window: float = 0.2
    sample_period: float = 0.1
    icl_rate: float | None = 20.0  # [1/s] scale-free gain (k_CL = rate N / lambda_max(S)); None: icl_gain
    icl_gain: float = 1.0
    kp: float = 30.0
    kd: float = 10.0
    reference_center: tuple[float, float, float] = (-0.5, 0.9, 0.0)
    reference_amplitude: tuple[float, float, float] = (1.3, 1.8, 1.4)
    reference_omega: tuple[float, float, float] = (0.7, 1.0, 1.3)
    reference_ramp: float = 8.0
    reference_phase: float = 0.0  # [rad] added to every joint's sinusoid (campaigns randomize it)
    initial_q: tuple[float, float, float] = (-0.5, 0.9, 0.0)
    theta_hat_0: tuple[float, float, float] | None = None
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)
    timestep: float | None = None  # physics step [s]; None: the MJCF's (20 ms)


def light_arm(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: LightArmConfig = LightArmConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the light-arm scenario from an MJCF of its structure (hinges ``shoulder``, ``elbow``, ``wrist``, site ``tip``)."""
    from ..exceptions import ConfigurationError

    model = model_path if isinstance(model_path, mujoco.MjModel) else mjcf.load_model(model_path)
    if config.timestep is not None:
        if not (isinstance(config.timestep, (int, float)) and np.isfinite(config.timestep) and config.timestep > 0):
            raise ConfigurationError(f"timestep must be positive and finite, got {config.timestep!r}")
        model.opt.timestep = float(config.timestep)

    def barrier_sets(m: mujoco.MjModel) -> list[BarrierSet]:
        table = BarrierSet(
            [HalfPlane([0.0, -1.0], -config.table_z, name="table")], SitePosition("tip", "xz"),
            gamma=Linear(config.gamma_gain), lift_gain=config.lift_gain,
        )
        joints = joint_limit_barriers(
            m, ["shoulder", "elbow", "wrist"], margin=config.joint_margin,
            gamma=Linear(config.gamma_gain), lift_gain=config.lift_gain,
        )
        return [table, joints]

    reference = JointSinusoids(config.reference_center, config.reference_amplitude, config.reference_omega, phase=config.reference_phase, ramp=config.reference_ramp)
    drawing = Drawing(lower=np.array([-0.5, -0.5]), upper=np.array([0.5, 0.5]), axis_names=("x", "z"), plane="xz", surface_depth=0.1)
    return mujoco_scenario(
        "light_arm", ModelSpec(model, config.uncertain_joints, initial_q=config.initial_q), barrier_sets,
        ComputedTorque(reference, kp=config.kp, kd=config.kd),
        Box(config.theta_lower, config.theta_upper), mode=mode,
        estimator=EstimatorSettings(
            window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate, theta_hat_0=config.theta_hat_0, self_check=config.self_check,
        ),
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound), nominal_knows_truth=nominal_knows_truth, drawing=drawing,
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


class LightArmRandomizer(JointRangeRandomizer):
    """The light arm: truth (mass, shoulder and elbow dampings) and estimate in the config's box, a start within
    :attr:`start_width` of the designed start in every joint and 0.01 inside every barrier, the sinusoids' common phase and amplitude (x0.8 .. x1.2), optionally
    the gain (the scale-free ``icl_rate`` when the config uses it, else ``k_CL``)."""

    name = "light_arm"
    margin = 0.01  # [m] and [rad]
    start_width = 0.25
    """[rad] Starts are drawn within this of ``config.initial_q`` in each joint, not in the whole ranges: at this
    inertia and step the motors cannot meet the robust rows (which icl uses until it has learned) from most of
    the joint space, so from far away both stop infeasible at once (measured: every one of a few such starts)."""

    config: LightArmConfig

    def __init__(self, config: LightArmConfig = LightArmConfig(), model: str | Path = DEFAULT_MODEL) -> None:
        super().__init__(config, model)

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        gains = scaled_gain(cfg, episode)
        overrides: dict[str, Any] = dict(
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            **gains,
        )
        config = replace(cfg, **overrides)
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return light_arm(model, mode=mode, config=config, solver=solver)


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(LightArmConfig(), **scale_free_overrides(args), timestep=args.timestep)
    return light_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--timestep", type=float, metavar="S", help="physics step [s] instead of the MJCF's 0.02")
    nominal_knows_truth_flag(KNOWS_TRUTH_HELP)(parser)


ENTRY = ReadyMade(
    "light_arm",
    "A light, heavily damped three-link arm at a 20 ms step (armature, tendon-driven motors, a spring) under the ICL safety filter.",
    _build, LightArmRandomizer, 30.0, str(DEFAULT_MODEL), _arguments,
)
"""``iclsafe run light_arm`` (and ``check``, ``campaign``), ``demos/light_arm.py``."""
