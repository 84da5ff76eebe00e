"""Per-step time of this checkout against another, interleaved in one run.

Runs ``iclsafe run NAME --mode icl --duration D --summary ...`` of this checkout and of ``--other``
(a checkout of another commit, e.g. ``git worktree add ../old <commit>``) alternately, in fresh
processes, with the same interpreter; the first round warms the Numba caches and is dropped. Prints
the median ``us_per_step`` of each and their ratio (this / other)::

    python benchmarks/against_checkout.py --other ../old --rounds 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent
RUN = "import sys; from iclsafe.command import main; sys.exit(main())"


def us_per_step(root: Path, scenario: str, duration: float) -> float:
    """One run's ``us_per_step`` with ``root``'s iclsafe first on the path."""
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "summary.json"
        env = {**os.environ, "PYTHONPATH": str(root)}
        subprocess.run(
            [sys.executable, "-c", RUN, "run", scenario, "--mode", "icl", "--duration", str(duration), "--summary", str(summary)],
            cwd=root, env=env, check=True, capture_output=True,
        )
        return float(json.loads(summary.read_text())["us_per_step"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--other", required=True, type=Path, help="the other checkout's root")
    parser.add_argument("--rounds", type=int, default=5, help="measured rounds (default 5; one more warms up)")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (default 5)")
    parser.add_argument("--scenarios", nargs="+", default=["point_mass", "paper_example", "two_link_arm"])
    args = parser.parse_args(argv)
    trees = {"this": HERE, "other": args.other.resolve()}
    runs: dict[str, dict[str, list[float]]] = {s: {t: [] for t in trees} for s in args.scenarios}
    for round_ in range(args.rounds + 1):
        for scenario in args.scenarios:
            for name, root in trees.items():
                us = us_per_step(root, scenario, args.duration)
                if round_:
                    runs[scenario][name].append(us)
    for scenario, by_tree in runs.items():
        this, other = statistics.median(by_tree["this"]), statistics.median(by_tree["other"])
        print(f"{scenario:14s} this {this:8.1f} us/step  other {other:8.1f} us/step  this/other {this / other:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
