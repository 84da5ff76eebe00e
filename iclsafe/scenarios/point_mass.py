"""The planar point-mass scenario: unknown mass and dampings, the paper's safe set plus a keep-out disk."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from ..filter import DEFAULT_SOLVER
from ..barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, Parabola, SitePosition
from ..control import ComputedTorque, EllipticSpiral
from ..filter import Mode
from ..parameters import Box
from .assembly import EstimatorSettings
from .mujoco_scenario import mujoco_scenario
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
        model_path,
        config.uncertain_joints,
        [barriers],
        ComputedTorque(reference, kp=config.kp, kd=config.kd),
        Box(config.theta_lower, config.theta_upper),
        mode=mode,
        initial_q=config.initial_q,
        estimator=EstimatorSettings(
            window=config.window, sample_period=config.sample_period, gain=config.icl_gain, rate=config.icl_rate, theta_hat_0=config.theta_hat_0, self_check=config.self_check,
        ),
        solver=solver,
        nominal_knows_truth=nominal_knows_truth,
        icl_bound=config.icl_bound,
        drawing=drawing,
        parameters={**asdict(config), "model": model_label(model_path), "solver": solver, "nominal_knows_truth": nominal_knows_truth},
    )
