#!/usr/bin/env python3
"""Planar point mass with unknown mass and dampings under the ICL safety filter.

Headless: prints a summary, writes --summary JSON and --rrd recording if asked.

    python demos/point_mass.py                     # icl, 60 s
    python demos/point_mass.py --compare           # robust, icl, oracle side by side
    python demos/point_mass.py --rrd out/pm.rrd --summary out/pm.json
    python demos/point_mass.py --model my_point_mass.xml   # other true mass / dampings
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("point_mass", argv, prog="point_mass.py")


if __name__ == "__main__":
    sys.exit(main())
