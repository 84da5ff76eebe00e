#!/usr/bin/env python3
"""Seconds from a process's start to its first physics step, and to its exit, for a ready-made scenario's command.

A warm start is what a user waits for before anything moves: the interpreter, the imports, the kernels loaded from
the cache, the scenario built and checked. This runs the scenario's command (what ``demos/<scenario>.py`` runs) with
the given flags in a fresh process ``--repeats`` times, and reports, per run, the time from just before the process
was spawned to the end of its first step (the end of the first call that makes steps: one step on the per-step path,
or a compiled chunk of up to 1000, some 50 ms on the point mass, so it is an upper bound) and to the process's exit.
Run it once first with the same ``NUMBA_CACHE_DIR`` to fill the cache.

    python benchmarks/first_step.py --repeats 5 -- --mode icl --duration 0.001
    python benchmarks/first_step.py -- --compare --rrd /tmp/pm.rrd --summary /tmp/pm.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The child: the scenario's command, with the wall clock at the end of its first step (or chunk) written to stderr once.
_CHILD = """
import sys, time
from iclsafe.simulation import loop as _loop
def _noting(method):
    def noted(self, *args, **kwargs):
        out = method(self, *args, **kwargs)
        if not _loop.__dict__.get("_first_step_noted"):
            _loop._first_step_noted = True
            sys.stderr.write("first-step-at %r\\n" % time.time())
            sys.stderr.flush()
        return out
    return noted
for _name in ("_step", "_compiled_steps"):
    setattr(_loop.ClosedLoop, _name, _noting(getattr(_loop.ClosedLoop, _name)))
from iclsafe.ready_made import run_ready_made
sys.exit(run_ready_made(sys.argv[1], sys.argv[2:]))
"""


def one_run(scenario: str, flags: list[str]) -> tuple[float, float]:
    """``(to the first step, to the exit)`` in seconds, from just before the spawn."""
    started = time.time()
    done = subprocess.run([sys.executable, "-c", _CHILD, scenario, *flags], capture_output=True, text=True, cwd=ROOT)
    ended = time.time()
    if done.returncode != 0:
        raise SystemExit(f"first_step.py: the command exited {done.returncode}: {done.stderr.strip().splitlines()[-1:]}")
    marks = [line for line in done.stderr.splitlines() if line.startswith("first-step-at ")]
    if not marks:
        raise SystemExit("first_step.py: the command ran no step")
    return float(marks[0].split()[1]) - started, ended - started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="point_mass", help="a ready-made scenario (default point_mass)")
    parser.add_argument("--repeats", type=int, default=5, help="runs (default 5)")
    parser.add_argument("--json", metavar="PATH", help="write the times here")
    parser.add_argument("flags", nargs="*", help="the command's flags (after --)")
    args = parser.parse_args(argv)
    runs = [one_run(args.scenario, args.flags) for _ in range(max(args.repeats, 1))]
    first, total = [r[0] for r in runs], [r[1] for r in runs]
    print(f"{args.scenario} {' '.join(args.flags)}")
    print("  to the first step [s]: " + " ".join(f"{x:.2f}" for x in first) + f"   median {statistics.median(first):.2f}")
    print("  to the exit [s]:       " + " ".join(f"{x:.2f}" for x in total) + f"   median {statistics.median(total):.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"first_step_s": first, "exit_s": total}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
