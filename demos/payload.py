#!/usr/bin/env python3
"""The 7-joint arm carrying an unknown payload under the ICL safety filter.

The arm of demos/panda.py with a payload in its hand: 1.5 kg at (0.02, -0.01, 0.13) m in the last link's
frame, known only to weigh 0-3 kg with its centre of mass in a 10 cm box. Unknown: the ten inertial
parameters of the last link with its payload and the dampings of joints 1, 2 and 4 (README, "An unknown
payload"). Headless; same flags as the point-mass demo.

    python demos/payload.py                          # icl, 30 s
    python demos/payload.py --compare --summary out/payload.json
    python demos/payload.py --change 15:link7.m=2.7355 --duration 30
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("payload", argv, prog="payload.py")


if __name__ == "__main__":
    sys.exit(main())
