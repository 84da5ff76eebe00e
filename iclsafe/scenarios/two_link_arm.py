"""The planar two-link arm: task-space barriers on the end effector plus joint-limit barriers."""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, SitePosition, joint_limit_barriers
from ..control import EllipticSpiral, TaskSpaceComputedTorque
from ..episode import EpisodeSpec
from ..exceptions import ConfigurationError
from ..filter import DEFAULT_SOLVER, Mode
from ..parameters import Box
from .assembly import EstimatorSettings, FilterSettings
from .entry import KNOWS_TRUTH_HELP, ReadyMade, config_overrides, nominal_knows_truth_flag
from .mujoco_scenario import ModelSpec, mujoco_scenario
from .mujoco_truth import model_with_truth
from .randomizer import JointRangeRandomizer, episode_overrides
from .scenario import MODELS_DIR, Drawing, Scenario, model_label

DEFAULT_MODEL = MODELS_DIR / "two_link_arm.xml"


@dataclass(frozen=True)
class TwoLinkArmConfig:
    """Gains and settings of the arm scenario (units: m, rad, s, kg, N m).

    The end effector (site ``end_effector``, world x-z plane) must stay above a table
    (``z >= table_z``), left of a wall (``x <= wall_x``) and out of a keep-out disk;
    both joints stay ``joint_margin`` inside their MJCF ranges. The reference is an
    ellipse in the x-z plane that grows for ``1/growth`` seconds and then crosses the
    table, the wall and the disk, and asks the elbow to fold past its limit.
    """

    site: str = "end_effector"
    uncertain_joints: tuple[str, ...] = ("shoulder", "elbow")
    table_z: float = -0.5
    wall_x: float = 0.65
    disk_center: tuple[float, float] = (0.25, -0.1)
    disk_radius: float = 0.07
    joint_margin: float = 0.1
    theta_lower: tuple[float, float, float] = (1.5, 0.0, 0.0)
    theta_upper: tuple[float, float, float] = (3.0, 1.0, 1.0)
    task_gamma: float = 6.0
    task_lift: float = 6.0
    joint_gamma: float = 6.0
    joint_lift: float = 6.0
    window: float = 0.1
    sample_period: float = 0.05
    icl_gain: float = 100.0
    icl_rate: float | None = None  # [1/s] scale-free gain instead of icl_gain (see EstimatorSettings)
    kp: float = 60.0
    kd: float = 16.0
    reference_center: tuple[float, float] = (0.45, -0.3)
    reference_radii: tuple[float, float] = (0.28, 0.28)
    reference_omega: float = 1.2
    reference_growth: float = 0.2
    reference_phase: float = 0.0  # [rad] where on the ellipse the reference starts (campaigns randomize it)
    initial_q: tuple[float, float] | None = None  # default: the end effector at the reference centre, at rest
    theta_hat_0: tuple[float, float, float] | None = None
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)


def inverse_kinematics(model: mujoco.MjModel, site: str, target: NDArray[np.float64], q0: NDArray[np.float64]) -> NDArray[np.float64]:
    """Joint positions that put ``site`` at ``target`` (x, z), by damped Newton steps on the kinematics."""
    data = mujoco.MjData(model)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    q = np.array(q0, dtype=float)
    jac = np.zeros((3, model.nv))
    for _ in range(100):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err = target - data.site_xpos[sid][[0, 2]]
        if np.linalg.norm(err) < 1e-12:
            return q
        mujoco.mj_jacSite(model, data, jac, None, sid)
        J = jac[[0, 2]]
        q = q + J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(2), err)
    raise ConfigurationError(f"cannot place {site!r} at {target.tolist()}: out of reach")


def two_link_arm(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: TwoLinkArmConfig = TwoLinkArmConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the arm scenario from an MJCF of the two-link structure (hinges ``shoulder``, ``elbow``)."""

    model = model_path if isinstance(model_path, mujoco.MjModel) else mjcf.load_model(model_path)
    center = np.asarray(config.reference_center, dtype=float)
    if config.initial_q is None:
        initial_q = inverse_kinematics(model, config.site, center, np.array([0.3, 1.5]))
    else:
        initial_q = np.asarray(config.initial_q, dtype=float)

    def barrier_sets(m: mujoco.MjModel) -> list[BarrierSet]:
        task = BarrierSet(
            [
                HalfPlane([0.0, -1.0], -config.table_z, name="table"),
                HalfPlane([1.0, 0.0], config.wall_x, name="wall"),
                KeepOutDisk(config.disk_center, config.disk_radius, name="keep_out"),
            ],
            SitePosition(config.site, "xz"),
            gamma=Linear(config.task_gamma),
            lift_gain=config.task_lift,
        )
        joints = joint_limit_barriers(
            m, config.uncertain_joints, margin=config.joint_margin,
            gamma=Linear(config.joint_gamma), lift_gain=config.joint_lift,
        )
        return [task, joints]

    reference = EllipticSpiral(
        radii=config.reference_radii, omega=config.reference_omega, growth=config.reference_growth,
        max_scale=1.0, center=center, phase=config.reference_phase,
    )
    controller = TaskSpaceComputedTorque(reference, config.site, "xz", kp=config.kp, kd=config.kd)
    drawing = Drawing(
        lower=np.array([-0.2, -0.9]), upper=np.array([1.0, 0.4]),
        reference_path=reference.path(2 * np.pi / config.reference_omega + 1.0 / config.reference_growth),
        axis_names=("x", "z"), plane="xz", surface_depth=0.2,
    )
    return mujoco_scenario(
        "two_link_arm", ModelSpec(model, config.uncertain_joints, initial_q=initial_q), barrier_sets, controller,
        Box(config.theta_lower, config.theta_upper),
        mode=mode,
        estimator=EstimatorSettings(
            window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate, theta_hat_0=config.theta_hat_0, self_check=config.self_check,
        ),
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound), nominal_knows_truth=nominal_knows_truth, drawing=drawing,
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


class TwoLinkArmRandomizer(JointRangeRandomizer):
    """The two-link arm: truth (mass scale, two dampings) and estimate in the config's box, a start anywhere in
    the joint ranges with the hand 1 cm inside the table, the wall and the disk and the joints 0.01 rad inside
    their barriers, the ellipse's phase and radii (x0.8 .. x1.2), optionally ``k_CL``."""

    name = "two_link_arm"
    margin = 0.01  # [m] and [rad]

    config: TwoLinkArmConfig

    def __init__(self, config: TwoLinkArmConfig = TwoLinkArmConfig(), model: str | Path = DEFAULT_MODEL) -> None:
        super().__init__(config, model)

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **episode_overrides(cfg, episode))
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return two_link_arm(model, mode=mode, config=config, solver=solver)


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(TwoLinkArmConfig(), **config_overrides(args))
    return two_link_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


ENTRY = ReadyMade(
    "two_link_arm",
    "A planar two-link arm with gravity, unknown mass scale and joint dampings, under the ICL safety filter.",
    _build, TwoLinkArmRandomizer, 60.0, str(DEFAULT_MODEL), nominal_knows_truth_flag(KNOWS_TRUTH_HELP),
)
"""``iclsafe run two_link_arm`` (and ``check``, ``campaign``), ``demos/two_link_arm.py``."""
