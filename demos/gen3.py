#!/usr/bin/env python3
"""A 7-joint arm with no armature (the Kinova Gen3 of MuJoCo Menagerie, adapted) under the ICL safety filter.

The pinch site must stay above a table and out of a keep-out sphere, and joints 2, 4 and 6
inside their ranges (1, 3, 5 and 7 are continuous), while a joint-space reference at about the
arm's rated joint speeds asks for more than all of them allow. Unknown: the total mass and the
dampings of joints 1, 2 and 4. 2 ms steps with no armature and no damping, as shipped (README,
"A 7-joint arm with no armature"). Headless; same flags as the point-mass demo.

    python demos/gen3.py                          # icl, 30 s
    python demos/gen3.py --compare --rrd out/gen3.rrd --summary out/gen3.json
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("gen3", argv, prog="gen3.py")


if __name__ == "__main__":
    sys.exit(main())
