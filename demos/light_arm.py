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

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("light_arm", argv, prog="light_arm.py")


if __name__ == "__main__":
    sys.exit(main())
