#!/usr/bin/env python3
"""A 7-joint arm (the Franka Emika Panda of MuJoCo Menagerie, as shipped) under the ICL safety filter.

The hand must stay above a table and out of a keep-out sphere, the wrist clear of the base, and
every joint inside its range, while a joint-space reference of ordinary speed asks for more than
all of them allow. Unknown: the total mass and the dampings of joints 1, 2 and 4. The shipped
position servos with their force limits, collidable links, 2 ms implicitfast steps (README, "A
7-joint arm"). Headless; same flags as the point-mass demo.

    python demos/panda.py                          # icl, 30 s
    python demos/panda.py --compare --rrd out/panda.rrd --summary out/panda.json
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("panda", argv, prog="panda.py")


if __name__ == "__main__":
    sys.exit(main())
