"""A 7-joint arm with no armature (the Kinova Gen3 of MuJoCo Menagerie, adapted): a table, a keep-out sphere and its joint limits."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..filter import DEFAULT_SOLVER
from ..barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, SitePosition, joint_limit_barriers
from ..control import ComputedTorque, JointSinusoids
from ..filter import Mode
from ..parameters import Box
from .assembly import EstimatorSettings
from .mujoco_scenario import mujoco_scenario
from .scenario import MODELS_DIR, Drawing, Scenario, model_label

DEFAULT_MODEL = MODELS_DIR / "gen3.xml"
JOINTS = tuple(f"joint_{i}" for i in range(1, 8))
LIMITED_JOINTS = ("joint_2", "joint_4", "joint_6")  # the shipped file leaves joints 1, 3, 5 and 7 continuous
HOME = (0.0, 0.26179939, 3.14159265, -2.26892803, 0.0, 0.95993109, 1.57079633)  # the shipped keyframe "home"
START = (0.0, 0.26179939, 3.14159265, -2.0, 0.0, 0.95993109, 1.57079633)
"""The start and the reference's centre: the shipped home pose with the elbow (joint 4) 0.27 rad less folded, so that
the reference's elbow sinusoid reaches only 0.13 rad past its limit (module ``Gen3Config``)."""
TOTAL_MASS = 8.1879  # [kg] the shipped inertials' sum, base included


@dataclass(frozen=True)
class Gen3Config:
    """Gains and settings of the no-armature 7-joint arm scenario (units: m, rad, s, kg, N m).

    ``models/gen3.xml``: 8.19 kg in all, no joint armature and no joint damping (as shipped), torque
    motors of +-105 N m (joints 1-4) and +-52 N m (5-7), 2 ms Euler steps, gravity. Unknown: the
    total mass (in [0.8, 1.25] x the truth) and the dampings of ``uncertain_joints`` (shipped 0, so
    a small absolute box [0, 1] N m s/rad). The pinch site must stay above a table
    (``z >= table_z``) and out of a keep-out sphere, and the three limited joints ``joint_margin``
    inside their ranges. The reference: one sinusoid per joint about ``START``, with amplitudes that
    reach past the limits of joints 4 and 6, the table and the sphere within ``reference_ramp``,
    at joint speeds ``A omega`` of 1.25-1.32 rad/s (the Gen3's rated speeds are about 1.2-1.4 rad/s).

    Tuned so that the oracle keeps every barrier feasibly (README, "A 7-joint arm with no
    armature"): with no armature the last joint's inertia about its axis is 6e-4 kg m^2, and the
    filter's least-change input (in N m) reaches its targets through the wrist, which then spins up
    (tens to hundreds of rad/s) wherever the arm is held at a barrier; with the shipped home pose as
    the centre (elbow reference 0.7 rad past its limit) and the unclipped nominal, the oracle was
    infeasible at 19-25 s. Hence ``START``, the elbow's smaller amplitude and ``error_limit``.
    """

    uncertain_joints: tuple[str, ...] = ("joint_1", "joint_2", "joint_4")
    table_z: float = 0.15
    sphere_center: tuple[float, float, float] = (0.0, 0.4, 0.45)
    sphere_radius: float = 0.1
    joint_margin: float = 0.05
    theta_lower: tuple[float, ...] = (0.8 * TOTAL_MASS, 0.0, 0.0, 0.0)
    theta_upper: tuple[float, ...] = (1.25 * TOTAL_MASS, 1.0, 1.0, 1.0)
    task_gamma: float = 5.0  # [1/s] class-K and lift gains, as the Panda's
    task_lift: float = 5.0
    joint_gamma: float = 5.0
    joint_lift: float = 5.0
    window: float = 0.1
    sample_period: float = 0.05
    icl_rate: float | None = 20.0  # [1/s] scale-free gain (k_CL = rate N / lambda_max(S)); None: icl_gain
    icl_gain: float = 1.0
    kp: float = 100.0
    kd: float = 20.0
    error_limit: float | None = 0.2  # [rad] clip of the nominal's position error (ComputedTorque); None: none
    reference_center: tuple[float, ...] = START
    reference_amplitude: tuple[float, ...] = (2.5, 1.1, 2.5, 0.7, 2.5, 1.3, 2.5)
    reference_omega: tuple[float, ...] = (0.5, 1.2, 0.5, 1.8, 0.5, 1.0, 0.5)
    reference_ramp: float = 2.0
    reference_phase: float = 0.0  # [rad] added to every joint's sinusoid (campaigns randomize it)
    initial_q: tuple[float, ...] = START
    theta_hat_0: tuple[float, ...] | None = None
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)


def gen3(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: Gen3Config = Gen3Config(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the no-armature 7-joint arm scenario from an MJCF of its structure (hinges ``joint_1..joint_7``,
    ``joint_2``, ``joint_4``, ``joint_6`` with ranges, site ``pinch_site``)."""
    from .. import mjcf

    model = model_path if isinstance(model_path, mujoco.MjModel) else mjcf.load_model(model_path)

    return mujoco_scenario(
        "gen3", model, config.uncertain_joints, lambda m: barrier_sets(m, config), controller(config),
        Box(config.theta_lower, config.theta_upper), mode=mode, initial_q=config.initial_q,
        estimator=estimator_settings(config), solver=solver, nominal_knows_truth=nominal_knows_truth,
        icl_bound=config.icl_bound, drawing=DRAWING,
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


DRAWING = Drawing(lower=np.array([-0.8, -0.1]), upper=np.array([0.8, 1.2]), axis_names=("x", "z"), plane="xz", surface_depth=0.7)


def barrier_sets(m: mujoco.MjModel, config: Gen3Config) -> list[BarrierSet]:
    """The table and the sphere on the pinch site, and the limited joints' limits, with ``config``'s margins and gains."""
    task = BarrierSet(
        [
            HalfPlane([0.0, 0.0, -1.0], -config.table_z, name="table"),
            KeepOutDisk(config.sphere_center, config.sphere_radius, name="sphere"),
        ],
        SitePosition("pinch_site", "xyz"), gamma=Linear(config.task_gamma), lift_gain=config.task_lift,
    )
    joints = joint_limit_barriers(m, LIMITED_JOINTS, margin=config.joint_margin, gamma=Linear(config.joint_gamma), lift_gain=config.joint_lift)
    return [task, joints]


def controller(config: Gen3Config) -> ComputedTorque:
    """Computed torque on one sinusoid per joint (``config``'s reference and gains)."""
    reference = JointSinusoids(
        config.reference_center, config.reference_amplitude, config.reference_omega,
        phase=config.reference_phase, ramp=config.reference_ramp,
    )
    return ComputedTorque(reference, kp=config.kp, kd=config.kd, error_limit=config.error_limit)


def estimator_settings(config: Gen3Config) -> EstimatorSettings:
    """``config``'s ICL settings."""
    return EstimatorSettings(
        window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate,
        theta_hat_0=config.theta_hat_0, self_check=config.self_check,
    )
