#!/usr/bin/env python3
"""Where a first run's compile time goes: every Numba compile of a run, with its own and its callees' seconds.

Runs a ready-made demo with an empty kernel cache (a temporary ``NUMBA_CACHE_DIR``, removed after, unless one is given) and records
Numba's ``numba:compile`` events. A kernel's *inclusive* time is its whole compile, the kernels it calls included
(Numba compiles a callee inside its caller's typing); its *exclusive* time is the rest: its own typing and lowering,
and LLVM's passes and object code over its linked module (which holds every callee again)::

    python benchmarks/compile_profile.py                       # point mass, --compare, 1 s per mode
    python benchmarks/compile_profile.py --demo panda --most 40
"""

from __future__ import annotations

import argparse
import collections
import os
import runpy
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", default="point_mass", help="a demos/NAME.py (default point_mass)")
    parser.add_argument("--duration", default="1", help="simulated seconds per mode (default 1)")
    parser.add_argument("--most", type=int, default=25, help="rows of the table (default 25)")
    args = parser.parse_args(argv)
    scratch = None
    if "NUMBA_CACHE_DIR" not in os.environ:  # (an empty cache of its own, removed at the end)
        scratch = tempfile.mkdtemp(prefix="iclsafe-compile-profile-")
        os.environ["NUMBA_CACHE_DIR"] = scratch
    from numba.core import event

    recorder = event.RecordingListener()
    event.register("numba:compile", recorder)
    start = time.perf_counter()
    sys.argv = [f"{args.demo}.py", "--compare", "--duration", args.duration]
    try:
        runpy.run_path(str(REPO / "demos" / f"{args.demo}.py"), run_name="__main__")
    except SystemExit:
        pass
    wall = time.perf_counter() - start
    inclusive: collections.Counter[str] = collections.Counter()
    exclusive: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    top: collections.Counter[str] = collections.Counter()
    stack: list[list] = []  # [name, start, seconds in callees]
    for ts, ev in recorder.buffer:
        f = ev.data["dispatcher"].py_func
        name = f"{f.__module__}.{f.__qualname__}"
        if ev.is_start:
            stack.append([name, ts, 0.0])
            continue
        name, began, callees = stack.pop()
        seconds = ts - began
        inclusive[name] += seconds
        exclusive[name] += seconds - callees
        count[name] += 1
        if stack:
            stack[-1][2] += seconds
        else:
            top[name] += seconds
    if scratch is not None:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"\nwall {wall:.1f} s, of it compiling {sum(top.values()):.1f} s")
    print(f"{'exclusive s':>12} {'inclusive s':>12} {'compiles':>9}  kernel")
    for name, seconds in exclusive.most_common(args.most):
        print(f"{seconds:12.2f} {inclusive[name]:12.2f} {count[name]:9d}  {name}")
    print("\ncompiled from Python (the roots):")
    for name, seconds in top.most_common():
        print(f"{seconds:12.2f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
