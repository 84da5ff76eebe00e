"""The planar point-mass scenario: unknown mass and dampings, the paper's safe set plus a keep-out disk.

A ready-made scenario in one module: its settings (:class:`PointMassConfig`), its builder
(:func:`point_mass`), its campaign episodes (:class:`PointMassRandomizer`) and its command
(:data:`ENTRY`, registered by its name in :data:`iclsafe.ready_made.NAMES`). Copy it to add one.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..episode import EpisodeSpec
from ..filter import DEFAULT_SOLVER
from ..barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, Parabola, SitePosition
from ..control import ComputedTorque, EllipticSpiral
from ..filter import Mode
from ..parameters import Box, ParameterSet
from .assembly import EstimatorSettings, FilterSettings
from .entry import ReadyMade, config_overrides, nominal_knows_truth_flag
from .mujoco_scenario import ModelSpec, mujoco_scenario
from .mujoco_truth import model_with_truth
from .randomizer import ScenarioRandomizer, episode_overrides
from .scenario import MODELS_DIR, Drawing, Scenario, model_label

DEFAULT_MODEL = MODELS_DIR / "point_mass.xml"


@dataclass(frozen=True)
class PointMassConfig:
    """Gains and settings of the point-mass scenario (units: m, s, kg, N).

    The safe set is eq. 26 with ``c = shape_c`` (two half-planes meeting at ``(0, c)``
    above, the parabola through ``(0, -c)`` below, corners at ``(+-c, 0)``) minus a
    keep-out disk at the centre. The reference starts inside the disk, grows over
    ``1/growth`` seconds into an ellipse that leaves the safe set every lap.

    ``Theta`` is a box: mass in [1, 3] kg, each damping in [0, 1.5] N s/m; the initial
    estimate is its centre. With opposing barriers (the disk and a wall) a much wider
    mass range makes the *robust* rows infeasible in the gap between them (the robust
    filter must brake as the heaviest mass and may only push as the lightest).
    """

    site: str = "center"
    uncertain_joints: tuple[str, ...] = ("x", "y")
    shape_c: float = 1.0
    disk_center: tuple[float, float] = (0.0, 0.0)
    disk_radius: float = 0.2
    theta_lower: tuple[float, float, float] = (1.0, 0.0, 0.0)
    theta_upper: tuple[float, float, float] = (3.0, 1.5, 1.5)
    gamma_gain: float = 2.0
    lift_gain: float = 2.0
    window: float = 0.1
    sample_period: float = 0.05
    icl_gain: float = 10.0
    icl_rate: float | None = None  # [1/s] scale-free gain instead of icl_gain (see EstimatorSettings)
    kp: float = 16.0
    kd: float = 8.0
    reference_radii: tuple[float, float] = (1.25, 1.05)
    reference_omega: float = 0.8
    reference_growth: float = 0.1
    reference_phase: float = 0.0  # [rad] where on the ellipse the reference starts (campaigns randomize it)
    initial_q: tuple[float, float] = (0.0, 0.45)
    theta_hat_0: tuple[float, float, float] | None = None  # default: centre of the box
    self_check: bool = True  # the estimator's self-check (False: demonstration only)
    icl_bound: str = "transported"  # "transported" or "paper" (eq. 17)


def point_mass(
    model_path: str | Path | mujoco.MjModel = DEFAULT_MODEL,
    mode: str | Mode = Mode.ICL,
    config: PointMassConfig = PointMassConfig(),
    *,
    solver: str = DEFAULT_SOLVER,
    nominal_knows_truth: bool = False,
) -> Scenario:
    """Build the point-mass scenario from an MJCF of the point-mass structure.

    Args:
        model_path: MJCF (a path, or a compiled model) with slide joints ``x``, ``y``, a site ``center`` and two motors;
            its mass and dampings are the truth (any values inside ``Theta``).
        mode: ``icl``, ``robust`` or ``oracle``.
        config: Gains and settings.
        solver: QP solver (``projection``, the compiled exact default; ``piqp``; or a qpsolvers name).
        nominal_knows_truth: The paper's variant: the nominal controller uses the true
            parameters (the filter still never does).
    """
    c = config.shape_c
    barriers = BarrierSet(
        barriers=[
            HalfPlane.from_coefficients([1.0, 1.0], -c, name="upper_right"),
            HalfPlane.from_coefficients([-1.0, 1.0], -c, name="upper_left"),
            Parabola(c, name="parabola"),
            KeepOutDisk(config.disk_center, config.disk_radius, name="keep_out"),
        ],
        coordinates=SitePosition(config.site, "xy"),
        gamma=Linear(config.gamma_gain),
        lift_gain=config.lift_gain,
    )
    reference = EllipticSpiral(
        radii=config.reference_radii,
        omega=config.reference_omega,
        growth=config.reference_growth,
        max_scale=1.0,
        phase=config.reference_phase,
    )
    margin = 0.25 * c
    drawing = Drawing(
        lower=np.array([-c - margin, -c - margin]),
        upper=np.array([c + margin, c + margin]),
        reference_path=reference.path(2 * np.pi / config.reference_omega + 1.0 / config.reference_growth),
    )
    return mujoco_scenario(
        "point_mass",
        ModelSpec(model_path, config.uncertain_joints, initial_q=config.initial_q),
        [barriers],
        ComputedTorque(reference, kp=config.kp, kd=config.kd),
        Box(config.theta_lower, config.theta_upper),
        mode=mode,
        estimator=EstimatorSettings(
            window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate, theta_hat_0=config.theta_hat_0, self_check=config.self_check,
        ),
        filter_settings=FilterSettings(solver=solver, icl_bound=config.icl_bound),
        nominal_knows_truth=nominal_knows_truth,
        drawing=drawing,
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )


class PointMassRandomizer(ScenarioRandomizer):
    """The point mass: truth (mass, two dampings) and estimate in the config's box, a start anywhere in the
    arena ``[-c, c]^2`` 2 cm inside every barrier, the ellipse's phase and radii (x0.8 .. x1.2), optionally ``k_CL``."""

    name = "point_mass"
    margin = 0.02  # [m] (the barriers are normalised: h is a distance)

    def __init__(self, config: PointMassConfig = PointMassConfig(), model: str | Path = DEFAULT_MODEL) -> None:
        self.config = config
        self.model = model

    def parameter_set(self) -> ParameterSet:
        return Box(self.config.theta_lower, self.config.theta_upper)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = self.config.shape_c
        return np.array([-c, -c]), np.array([c, c])

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **episode_overrides(cfg, episode))
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return point_mass(model, mode=mode, config=config, solver=solver)


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PointMassConfig(), **config_overrides(args))
    return point_mass(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


ENTRY = ReadyMade(
    "point_mass",
    "Planar point mass with unknown mass and dampings under the ICL safety filter.",
    _build, PointMassRandomizer, 60.0, str(DEFAULT_MODEL),
    nominal_knows_truth_flag("the paper's variant: the nominal controller uses the true parameters (the filter never does)"),
)
"""``iclsafe run point_mass``, ``iclsafe check point_mass``, ``iclsafe campaign point_mass``, ``demos/point_mass.py``."""
