#!/usr/bin/env python3
"""Planar point mass with unknown mass and dampings under the ICL safety filter.

Headless: prints a summary, writes --summary JSON and --rrd recording if asked.

    python demos/point_mass.py                     # icl, 60 s
    python demos/point_mass.py --compare           # robust, icl, oracle side by side
    python demos/point_mass.py --rrd out/pm.rrd --summary out/pm.json
    python demos/point_mass.py --model my_point_mass.xml   # other true mass / dampings
"""

from __future__ import annotations

import argparse
import sys

from dataclasses import replace

from iclsafe.cli import config_overrides, run_demo
from iclsafe.scenarios import POINT_MASS_MODEL, PointMassConfig, Scenario, point_mass


def build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PointMassConfig(), **config_overrides(args))
    return point_mass(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--nominal-knows-truth", action="store_true",
        help="the paper's variant: the nominal controller uses the true parameters (the filter never does)",
    )


def main(argv: list[str] | None = None) -> int:
    return run_demo(
        argv,
        prog="point_mass.py",
        description=__doc__.splitlines()[0],
        build=build,
        default_duration=60.0,
        default_model=str(POINT_MASS_MODEL),
        add_arguments=add_arguments,
    )


if __name__ == "__main__":
    sys.exit(main())
