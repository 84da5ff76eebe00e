#!/usr/bin/env python3
"""A light, heavily damped three-link arm at a 20 ms step (armature, tendon-driven motors, a spring) under the ICL safety filter.

The tip must stay above a table and every joint inside its range while a joint-space
sinusoid asks for more. The step, the implicit damping and the armature are what the
discrete-step rows are for (README, "What the guarantee covers"). Headless; same flags as
the point-mass demo, plus --timestep.

    python demos/light_arm.py                      # icl, 30 s at 20 ms
    python demos/light_arm.py --compare --timestep 0.001
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from iclsafe.cli import config_overrides, run_demo
from iclsafe.scenarios import LIGHT_ARM_MODEL, LightArmConfig, Scenario, light_arm


def build(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = config_overrides(args)
    if args.icl_gain is not None and args.icl_rate is None:
        overrides["icl_rate"] = None  # an explicit k_CL replaces the scenario's scale-free rate
    config = replace(LightArmConfig(), **overrides, timestep=args.timestep)
    return light_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--timestep", type=float, metavar="S", help="physics step [s] instead of the MJCF's 0.02")
    parser.add_argument(
        "--nominal-knows-truth", action="store_true",
        help="the nominal controller uses the true parameters (the filter never does)",
    )


def main(argv: list[str] | None = None) -> int:
    return run_demo(
        argv,
        prog="light_arm.py",
        description=__doc__.splitlines()[0],
        build=build,
        default_duration=30.0,
        default_model=str(LIGHT_ARM_MODEL),
        add_arguments=add_arguments,
    )


if __name__ == "__main__":
    sys.exit(main())
