#!/usr/bin/env python3
"""A planar two-link arm with gravity, unknown mass scale and joint dampings, under the ICL safety filter.

The end effector must stay above a table, left of a wall and out of a keep-out disk; both
joints stay inside their MJCF ranges. Headless; same flags as the point-mass demo.

    python demos/two_link_arm.py                   # icl, 60 s
    python demos/two_link_arm.py --compare --rrd out/arm.rrd --summary out/arm.json
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from iclsafe.cli import config_overrides, run_demo
from iclsafe.scenarios import TWO_LINK_ARM_MODEL, Scenario, TwoLinkArmConfig, two_link_arm


def build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(TwoLinkArmConfig(), **config_overrides(args))
    return two_link_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--nominal-knows-truth", action="store_true",
        help="the nominal controller uses the true parameters (the filter never does)",
    )


def main(argv: list[str] | None = None) -> int:
    return run_demo(
        argv,
        prog="two_link_arm.py",
        description=__doc__.splitlines()[0],
        build=build,
        default_duration=60.0,
        default_model=str(TWO_LINK_ARM_MODEL),
        add_arguments=add_arguments,
    )


if __name__ == "__main__":
    sys.exit(main())
