#!/usr/bin/env python3
"""The seed paper's Section VI example (eq. 24-26) through the iclsafe estimator and filter.

    python demos/paper_example.py                        # icl, 30 s
    python demos/paper_example.py --compare --figures docs/figures
    python demos/paper_example.py --mode robust --summary out/paper_robust.json

Prints the paper's headline numbers (max B before 7.3 s and after 10.4 s) next to the
usual summary; --figures DIR writes Fig. 1 (phase portrait) and Fig. 2 (inputs,
estimation error and bound, barriers) as PNGs.
"""

from __future__ import annotations

import sys

from iclsafe.ready_made import run_ready_made


def main(argv: list[str] | None = None) -> int:
    return run_ready_made("paper_example", argv, prog="paper_example.py")


if __name__ == "__main__":
    sys.exit(main())
