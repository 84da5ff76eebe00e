#!/usr/bin/env python3
"""Public arm models as their makers ship them, under the filter: meshes replaced by primitives, nothing else edited.

Give a checkout of google-deepmind/mujoco_menagerie (not shipped here). For each arm below its MJCF is read, every
mesh asset dropped and every mesh geom made a 1 cm sphere (the arms' bodies carry explicit inertials, so the dynamics
do not change; the visual geoms do not collide), and the model is loaded by iclsafe as it is: its integrator, its
position servos with their kp, kv and forcerange, its collidable geoms. Then one closed loop per mode: the end body
above a plane (``z >= table``), every ranged joint 0.05 rad inside its range, computed torque on one sinusoid per
joint about the home keyframe (amplitude 0.6 rad), the total mass and three joints' dampings unknown
(``Theta``: mass x0.85 .. x1.15, damping x0.5 .. x1.5, at least 0 .. 1)::

    python benchmarks/public_arms.py --menagerie ~/src/mujoco_menagerie --duration 30
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from iclsafe import mjcf
from iclsafe.barriers import BarrierSet, BodyPosition, HalfPlane, Linear, joint_limit_barriers
from iclsafe.control import ComputedTorque, JointSinusoids
from iclsafe.exceptions import IclSafeError
from iclsafe.parameters import Box
from iclsafe.scenarios import EstimatorSettings, FilterSettings, ModelSpec, mujoco_scenario


@dataclass(frozen=True)
class Arm:
    """One public arm: its file in the collection, the body kept above the plane ``z >= table`` [m], the home pose
    [rad] and the joints whose damping is unknown."""

    file: str
    body: str
    table: float
    home: tuple[float, ...]
    uncertain: tuple[str, ...]


ARMS = {
    "ur5e": Arm("universal_robots_ur5e/ur5e.xml", "wrist_3_link", 0.05, (-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0),
                ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")),
    "iiwa14": Arm("kuka_iiwa_14/iiwa14.xml", "link7", 0.3, (0.0, 0.785398, 0.0, -1.5708, 0.0, 0.0, 0.0), ("joint1", "joint2", "joint4")),
    "lite6": Arm("ufactory_lite6/lite6.xml", "link6", 0.1, (0.0, 0.0, 1.57, 0.0, 1.57, 0.0), ("joint1", "joint2", "joint3")),
}


def without_meshes(text: str) -> str:
    """The MJCF with its mesh assets dropped and each mesh geom a sphere of 1 cm (nothing else changed)."""
    text = re.sub(r"\s*<mesh [^>]*/>", "", text)
    text = re.sub(r' meshdir="[^"]*"', "", text)
    text = text.replace('type="mesh"', 'type="sphere" size="0.01"')
    text = re.sub(r' mesh="[^"]*"', ' type="sphere" size="0.01"', text)
    # (a geom that had both a class type="mesh" default and a mesh= attribute keeps one type)
    return re.sub(r'(type="sphere" size="0.01")((?:\s+\w+="[^"]*")*?)\s+type="sphere" size="0.01"', r"\1\2", text)


def run(arm: Arm, model: mujoco.MjModel, mode: str, duration: float) -> str:
    """One closed loop of ``arm`` in ``mode``: its summary line."""
    joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[a, 0])) for a in range(model.nu)]
    truth = mjcf.true_parameters(model, arm.uncertain)
    lower = np.r_[0.85 * truth[0], 0.5 * truth[1:]]
    upper = np.r_[1.15 * truth[0], np.maximum(1.5 * truth[1:], 1.0)]
    start = np.r_[1.1 * truth[0], np.maximum(1.3 * truth[1:], 0.5)]
    ranged = [j for j in joints if model.jnt_limited[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]]
    home = np.asarray(arm.home)

    def sets(m: mujoco.MjModel) -> list[BarrierSet]:
        table = BarrierSet([HalfPlane([0.0, 0.0, -1.0], -arm.table, name="table")], BodyPosition(arm.body, "xyz"),
                           gamma=Linear(5.0), lift_gain=5.0)
        return [table, joint_limit_barriers(m, ranged, margin=0.05, gamma=Linear(5.0), lift_gain=5.0)]

    reference = JointSinusoids(home, 0.6, 1.2 + 0.3 * np.arange(home.size), ramp=2.0)
    scenario = mujoco_scenario(
        "public_arm", ModelSpec(model, arm.uncertain, initial_q=home), sets, ComputedTorque(reference, kp=100.0, kd=20.0),
        Box(lower, upper), mode=mode, estimator=EstimatorSettings(window=0.1, sample_period=0.05, rate=2.0, theta_hat_0=start),
        filter_settings=FilterSettings(input_weight="inertia"),
    )
    began = time.perf_counter()
    s = scenario.run(duration).summary
    return (f"[{mode}] {s.status}, {s.steps} steps, h > 0 on {s.barrier_violation_steps}, infeasible {s.infeasible_steps}, "
            f"max h {s.max_barrier:.4g}, certificate violated on {s.bound_violation_steps}, resets {len(s.certificate_resets)}, filter active "
            f"{s.filter_active_fraction:.0%}, {time.perf_counter() - began:.1f} s wall")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--menagerie", type=Path, required=True, help="a checkout of google-deepmind/mujoco_menagerie")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run (default 30)")
    parser.add_argument("--modes", default="icl,oracle", help="comma-separated modes (default icl,oracle)")
    parser.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated arms (default {','.join(ARMS)})")
    args = parser.parse_args(argv)
    for name in args.arms.split(","):
        arm = ARMS[name]
        path = args.menagerie / arm.file
        try:
            model = mjcf.load_model(without_meshes(path.read_text()), is_xml=True)
            problems = mjcf.unsupported_features(model, arm.uncertain)
        except (OSError, IclSafeError) as error:
            print(f"{name}: {error}")
            continue
        if problems:
            print(f"{name}: refused: " + "; ".join(problems))
            continue
        print(f"{name} ({arm.file}, integrator {mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix('mjINT_')}, "
              f"{len(mjcf.possible_contacts(model))} geom pairs that can touch): accepted", flush=True)
        for mode in args.modes.split(","):
            print("   ", run(arm, model, mode, args.duration), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
