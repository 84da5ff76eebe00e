"""A 7-joint arm with no armature (the Kinova Gen3 of MuJoCo Menagerie, adapted): a table, a keep-out sphere and its joint limits."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from ..filter import DEFAULT_SOLVER, Mode
from .entry import KNOWS_TRUTH_HELP, ReadyMade, nominal_knows_truth_flag, scale_free_overrides
from .panda import PandaConfig, PandaRandomizer, arm_scenario
from .scenario import MODELS_DIR, Drawing, Scenario

DEFAULT_MODEL = MODELS_DIR / "gen3.xml"
JOINTS = tuple(f"joint_{i}" for i in range(1, 8))
LIMITED_JOINTS = ("joint_2", "joint_4", "joint_6")  # the shipped file leaves joints 1, 3, 5 and 7 continuous
HOME = (0.0, 0.26179939, 3.14159265, -2.26892803, 0.0, 0.95993109, 1.57079633)  # the shipped keyframe "home"
START = (0.0, 0.26179939, 3.14159265, -2.0, 0.0, 0.95993109, 1.57079633)
"""The start and the reference's centre: the shipped home pose with the elbow (joint 4) 0.27 rad less folded, so that
the reference's elbow sinusoid reaches only 0.13 rad past its limit (module ``Gen3Config``)."""
TOTAL_MASS = 8.1879  # [kg] the shipped inertials' sum, base included


@dataclass(frozen=True)
class Gen3Config(PandaConfig):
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
    filter's least-change input in N m reaches its targets through the wrist, which then spins up
    (tens to hundreds of rad/s) wherever the arm is held at a barrier; with the shipped home pose as
    the centre (elbow reference 0.7 rad past its limit) and the unclipped nominal, the oracle was
    infeasible at 19-25 s. Hence ``START``, the elbow's smaller amplitude, ``error_limit`` and the
    filter's metric ``input_weight = "inertia"`` (each actuator weighted by the acceleration it gives
    its own joint, :func:`~iclsafe.mjcf.response_weight`): with it the oracle is feasible in every
    episode of a 50-episode campaign (8 infeasible before).

    The speed limit ``|v_j| <= speed_limit`` on every joint (:func:`~iclsafe.barriers.joint_speed_barriers`):
    the filter's corrections of one step leave speeds behind that no position barrier watches (joints 1 and 3
    turning against each other, the last wrist rolling), and over the whole of ``Theta`` the rows' bound on
    what the unknown parameters do in one step grows with those speeds until no input meets it. Measured
    over 30 s from the start (README, "A 7-joint arm with no armature"): robust had 103 infeasible steps
    (33 of them with an input for every model of the box) with no limit, 119 (4) at 3 rad/s, 15 at 2 rad/s
    and none at 1.5 rad/s.
    """

    uncertain_joints: tuple[str, ...] = ("joint_1", "joint_2", "joint_4")
    table_z: float = 0.15
    guarded_bodies: tuple[str, ...] = ()
    column_radius: float | None = None
    sphere_center: tuple[float, float, float] = (0.0, 0.4, 0.45)
    sphere_radius: float = 0.1
    theta_lower: tuple[float, ...] = (0.8 * TOTAL_MASS, 0.0, 0.0, 0.0)
    theta_upper: tuple[float, ...] = (1.25 * TOTAL_MASS, 1.0, 1.0, 1.0)
    error_limit: float | None = 0.2  # [rad] clip of the nominal's position error (ComputedTorque); None: none
    reference_center: tuple[float, ...] = START
    reference_amplitude: tuple[float, ...] = (2.5, 1.1, 2.5, 0.7, 2.5, 1.3, 2.5)
    reference_omega: tuple[float, ...] = (0.5, 1.2, 0.5, 1.8, 0.5, 1.0, 0.5)
    initial_q: tuple[float, ...] = START
    input_weight: str | None = "inertia"
    speed_limit: float | None = 1.5  # [rad/s] every joint (the Gen3's rated speeds are about 1.2-1.4 rad/s)
    # (the margins, class-K and lift gains (5), estimator settings and nominal gains are the Panda's)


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
    return arm_scenario("gen3", model_path, mode, config, "pinch_site", LIMITED_JOINTS, DRAWING, solver=solver,
                        nominal_knows_truth=nominal_knows_truth)


DRAWING = Drawing(lower=np.array([-0.8, -0.1]), upper=np.array([0.8, 1.2]), axis_names=("x", "z"), plane="xz", surface_depth=0.7)


class Gen3Randomizer(PandaRandomizer):
    """The 7-joint arm with no armature: truth (mass, three dampings) and estimate in the config's box, a
    start within :attr:`start_width` of ``config.initial_q`` in every joint (inside the limited joints'
    ranges; joints 1, 3, 5 and 7 are continuous), and 0.01 inside every barrier), the sinusoids' common phase
    and amplitude (x0.8 .. x1.2), optionally the scale-free gain ``icl_rate``."""

    name = "gen3"
    scenario = staticmethod(gen3)  # type: ignore[assignment]  # (it takes a Gen3Config, the config this randomizer holds)

    def __init__(self, config: Gen3Config = Gen3Config(), model: str | Path = DEFAULT_MODEL) -> None:
        super().__init__(config, model)


def _build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(Gen3Config(), **scale_free_overrides(args))
    return gen3(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


ENTRY = ReadyMade(
    "gen3",
    "A 7-joint arm with no armature (Kinova Gen3, 2 ms, no armature and no damping as shipped) with unknown mass and "
    "three dampings: a table, a keep-out sphere and its three joint limits, under the ICL safety filter.",
    _build, Gen3Randomizer, 30.0, str(DEFAULT_MODEL), nominal_knows_truth_flag(KNOWS_TRUTH_HELP),
)
"""``iclsafe run gen3`` (and ``check``, ``campaign``), ``demos/gen3.py``."""
