"""A 7-joint arm (the Franka Emika Panda of MuJoCo Menagerie, as shipped): a table, a keep-out sphere, its own links and every joint limit."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from .. import mjcf
from ..barriers import BarrierSet, BodyPosition, HalfPlane, KeepOutCapsule, KeepOutDisk, Linear, SitePosition, joint_limit_barriers, joint_speed_barriers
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

DEFAULT_MODEL = MODELS_DIR / "panda.xml"
JOINTS = tuple(f"joint{i}" for i in range(1, 8))
HOME = (0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853)


@dataclass(frozen=True)
class PandaConfig:
    """Gains and settings of the 7-joint arm scenario (units: m, rad, s, kg, N m).

    ``models/panda.xml``, as its maker ships it (meshes replaced by collidable primitives, implicitfast): 16.7 kg
    in all, joint armature 0.1 kg m^2 and damping 1 N m s/rad on every joint, position servos (the input is each
    one's target, rad) with force limits of +-87 N m (joints 1-4) and +-12 N m (5-7), 2 ms steps, gravity.
    Unknown: the total mass and the dampings of ``uncertain_joints``. The hand (site ``hand``) must stay above a
    table (``z >= table_z``) and out of a keep-out sphere, the origins of ``guarded_bodies`` above the table, the
    hand and those origins ``column_radius`` from the base's column (a contact stops a run: the wrist must not
    fold onto the base or link1), and every joint ``joint_margin`` inside its range. The reference: one sinusoid per joint about the home pose, with
    amplitudes that reach past every joint's limits within about 2 s (the ramp), at joint speeds of up
    to about 2.5 rad/s.
    """

    uncertain_joints: tuple[str, ...] = ("joint1", "joint2", "joint4")
    table_z: float = 0.2
    # the arm's own links: the origins of guarded_bodies keep the table too, and they and the hand stay column_radius
    # from the base's column (the z axis up to column_top), so that the wrist's and hand's capsules never touch the
    # base or link1 (README, "A 7-joint arm"); () and None: neither
    guarded_bodies: tuple[str, ...] = ("link6", "link7")
    column_radius: float | None = 0.145  # [m]
    column_top: float = 0.333  # [m]
    sphere_center: tuple[float, float, float] = (0.45, 0.35, 0.45)
    sphere_radius: float = 0.12
    joint_margin: float = 0.05
    theta_lower: tuple[float, ...] = (12.0, 0.0, 0.0, 0.0)
    theta_upper: tuple[float, ...] = (22.0, 2.0, 2.0, 2.0)
    # class-K and lift gains [1/s]: at 10 the reference drove 2 of 50 campaign episodes (seed 0) into
    # states at ~15 s where no torque in the motors' box met the table's and joints 2 and 4's targets
    # together (the feasibility oracle found none, in oracle mode too; measured on the arm adapted to
    # torque motors, before the model carried its servos); at 5 the arm nears its barriers slowly
    # enough to brake at every one of them at once (on the shipped arm too: 50 episodes, none infeasible)
    task_gamma: float = 5.0
    task_lift: float = 5.0
    joint_gamma: float = 5.0
    joint_lift: float = 5.0
    window: float = 0.1
    sample_period: float = 0.05
    icl_rate: float | None = 20.0  # [1/s] scale-free gain (k_CL = rate N / lambda_max(S)); None: icl_gain
    icl_gain: float = 1.0
    kp: float = 100.0
    kd: float = 20.0
    error_limit: float | None = None  # [rad] clip of the nominal's position error (ComputedTorque); None: none
    speed_limit: float | None = None  # [rad/s] every joint's |v_j| (barriers.joint_speed_barriers); None: no speed limit
    speed_gamma: float | None = None  # [1/s] class-K gain of the speed limits; None: 1/dt (the limit itself at every step)
    reference_center: tuple[float, ...] = HOME
    reference_amplitude: tuple[float, ...] = (3.1, 1.9, 3.1, 1.7, 3.1, 2.3, 3.0)
    reference_omega: tuple[float, ...] = (0.5, 0.7, 0.45, 0.8, 0.6, 0.7, 0.6)
    reference_ramp: float = 2.0
    reference_phase: float = 0.0  # [rad] added to every joint's sinusoid (campaigns randomize it)
    initial_q: tuple[float, ...] = HOME
    theta_hat_0: tuple[float, ...] | None = None
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)
    input_weight: str | tuple[float, ...] | None = None  # the filter's QP metric (mujoco_scenario): None (ones), "inertia" or one per actuator


def panda(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: PandaConfig = PandaConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the 7-joint arm scenario from an MJCF of its structure (hinges ``joint1..joint7``, site ``hand``)."""
    return arm_scenario("panda", model_path, mode, config, "hand", JOINTS, DRAWING, solver=solver, nominal_knows_truth=nominal_knows_truth)


def arm_scenario(
    name: str, model_path: str | Path | mujoco.MjModel, mode: str | Mode, config: PandaConfig, site: str, limited_joints: Sequence[str],
    drawing: Drawing, *, solver: str, nominal_knows_truth: bool,
) -> Scenario:
    """A 7-joint arm's scenario from ``config`` (:class:`PandaConfig` or a subclass with other defaults): the barriers
    of :func:`barrier_sets` (the table, the sphere and the base's column on ``site``, the link barriers of
    ``config.guarded_bodies``, the limits of ``limited_joints``), computed torque on one sinusoid per joint."""

    model = model_path if isinstance(model_path, mujoco.MjModel) else mjcf.load_model(model_path)

    return mujoco_scenario(
        name, ModelSpec(model, config.uncertain_joints, initial_q=config.initial_q), lambda m: barrier_sets(m, config, site, limited_joints),
        controller(config), Box(config.theta_lower, config.theta_upper), mode=mode,
        estimator=estimator_settings(config), nominal_knows_truth=nominal_knows_truth, drawing=drawing,
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound, input_weight=config.input_weight),
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


DRAWING = Drawing(lower=np.array([-0.9, -0.1]), upper=np.array([0.9, 1.3]), axis_names=("x", "z"), plane="xz", surface_depth=0.8)


def barrier_sets(m: mujoco.MjModel, config: PandaConfig, site: str = "hand", limited_joints: Sequence[str] = JOINTS) -> list[BarrierSet]:
    """The table, the sphere and the base's column on ``site``, the table and the column on each of
    ``config.guarded_bodies``' origins, the limits of ``limited_joints`` and, with ``config.speed_limit``, every actuated
    joint's speed limit, with ``config``'s margins and gains."""
    task = BarrierSet(
        [HalfPlane([0.0, 0.0, -1.0], -config.table_z, name="table"), KeepOutDisk(config.sphere_center, config.sphere_radius, name="sphere"),
         *_column(config, "column")],
        SitePosition(site, "xyz"), gamma=Linear(config.task_gamma), lift_gain=config.task_lift,
    )
    above = [
        BarrierSet([HalfPlane([0.0, 0.0, -1.0], -config.table_z, name=f"table {body}"), *_column(config, f"column {body}")],
                   BodyPosition(body, "xyz"), gamma=Linear(config.task_gamma), lift_gain=config.task_lift)
        for body in config.guarded_bodies
    ]
    joints = joint_limit_barriers(m, limited_joints, margin=config.joint_margin, gamma=Linear(config.joint_gamma), lift_gain=config.joint_lift)
    if config.speed_limit is None:
        return [task, *above, joints]
    actuated = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, int(m.actuator_trnid[i, 0])) for i in range(m.nu)]
    speed_gamma = 1.0 / float(m.opt.timestep) if config.speed_gamma is None else config.speed_gamma
    return [task, *above, joints, joint_speed_barriers(actuated, config.speed_limit, gamma=Linear(speed_gamma))]


def _column(config: PandaConfig, name: str) -> list[KeepOutCapsule]:
    """The keep-out capsule about the base's column (the z axis from 0 to ``column_top``), or none."""
    if config.column_radius is None:
        return []
    return [KeepOutCapsule((0.0, 0.0, 0.0), (0.0, 0.0, config.column_top), config.column_radius, name=name)]


def controller(config: PandaConfig) -> ComputedTorque:
    """Computed torque on one sinusoid per joint (``config``'s reference and gains)."""
    reference = JointSinusoids(
        config.reference_center, config.reference_amplitude, config.reference_omega,
        phase=config.reference_phase, ramp=config.reference_ramp,
    )
    return ComputedTorque(reference, kp=config.kp, kd=config.kd, error_limit=config.error_limit)


def estimator_settings(config: PandaConfig) -> EstimatorSettings:
    """``config``'s ICL settings."""
    return EstimatorSettings(
        window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate,
        theta_hat_0=config.theta_hat_0, self_check=config.self_check,
    )


class PandaRandomizer(JointRangeRandomizer):
    """The 7-joint arm: truth (mass, three dampings) and estimate in the config's box, a start within
    :attr:`start_width` of the home pose in every joint (and 0.01 inside every barrier), the sinusoids'
    common phase and amplitude (x0.8 .. x1.2), optionally the scale-free gain ``icl_rate``."""

    name = "panda"
    scenario = staticmethod(panda)
    """The scenario an episode is built with (a subclass for another arm of the Panda's form gives its own)."""
    margin = 0.01  # [m] and [rad]
    start_width = 0.5
    """[rad] Starts are drawn within this of ``config.initial_q`` in each joint (the home pose, above the
    table and clear of the sphere); the reference then sweeps every joint past its limits."""

    config: PandaConfig

    def __init__(self, config: PandaConfig = PandaConfig(), model: str | Path = DEFAULT_MODEL) -> None:
        super().__init__(config, model)

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        gains = scaled_gain(cfg, episode)
        config = replace(
            cfg,
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            **gains,
        )
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return self.scenario(model, mode=mode, config=config, solver=solver)


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PandaConfig(), **scale_free_overrides(args))
    return panda(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


ENTRY = ReadyMade(
    "panda",
    "A 7-joint arm (Franka Emika Panda as shipped: position servos with force limits, collidable links) with unknown "
    "mass and three dampings: a table, a keep-out sphere, its own base and every joint limit, under the ICL safety filter.",
    _build, PandaRandomizer, 30.0, str(DEFAULT_MODEL), nominal_knows_truth_flag(KNOWS_TRUTH_HELP),
)
"""``iclsafe run panda`` (and ``check``, ``campaign``), ``demos/panda.py``."""
