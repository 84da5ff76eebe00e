#!/usr/bin/env python3
"""A planar two-link arm with gravity, unknown mass scale and joint dampings, under the ICL safety filter.

The end effector must stay above a table, left of a wall and out of a keep-out disk; both
joints stay inside their MJCF ranges. Headless; same flags as the point-mass demo.

    python demos/two_link_arm.py                   # icl, 60 s
    python demos/two_link_arm.py --compare --rrd out/arm.rrd --summary out/arm.json
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("two_link_arm", argv, prog="two_link_arm.py")


if __name__ == "__main__":
    sys.exit(main())
