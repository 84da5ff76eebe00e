#!/usr/bin/env python3
"""Where a run's time goes inside the compiled code: a sampling profile by stack, through ``gdb``.

Numba registers the machine code it loads with gdb's JIT interface, so gdb names every compiled kernel in a
backtrace (``perf`` does not: it shows them as bare addresses). This starts a long run of a ready-made scenario in
a child process, lets it warm up (kernels loaded from the cache, the first chunks run), then stops it ``--samples``
times at about ``--interval`` seconds apart, reads the stack each time, and prints the share of samples in which
each function is on the stack (inclusive), at the top (self), and the most frequent top three frames::

    python benchmarks/profile_steps.py                              # point mass, icl, 300 samples
    python benchmarks/profile_steps.py --scenario panda --samples 500

Needs ``gdb`` on the PATH and a kernel that lets you attach to your own child (``ptrace_scope`` 0 or 1). Numbers
are shares of the samples; "outside the chunks" is everything not under the compiled chunk (Python between
chunks, the per-step path).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

_IN_GDB = "gdb" in sys.modules or os.environ.get("ICLSAFE_PROFILE_IN_GDB") == "1"
_BOILERPLATE = re.compile(r"^(_start|PyRun|__libc_|Py_|_Py|pymain|pyrun|run_mod|run_eval|PyEval|Dispatcher_call|cpython::)")


def _short(name: str | None) -> str:
    """A readable name for a frame: Numba's mangled ``_ZN7iclsafe...`` names as ``module::function``."""
    if not name:
        return "?"
    match = re.match(r"_ZN((?:\d+[A-Za-z_0-9]+?)+)B\d", name)
    if match:
        parts, rest = [], match.group(1)
        while rest:
            digits = re.match(r"\d+", rest)
            if digits is None:
                break
            size = int(digits.group(0))
            rest = rest[len(digits.group(0)):]
            parts.append(rest[:size])
            rest = rest[size:]
        name = "::".join(parts)
    name = re.sub(r"\[abi.*", "", name).replace("iclsafe::", "").replace("_3clocals_3e::_3clambda_3e", "<lambda>")
    return name


def _sample_in_gdb(samples: int, interval: float, top: int) -> None:
    """Run inside gdb (attached to the child): stop it ``samples`` times and print the tables."""
    import signal
    import threading

    import gdb  # type: ignore[import-not-found]

    pid = gdb.selected_inferior().pid
    gdb.execute("handle SIGUSR2 stop print nopass", to_string=True)
    inclusive: Counter[str] = Counter()
    own: Counter[str] = Counter()
    chains: Counter[str] = Counter()
    for _ in range(samples):
        threading.Timer(interval, lambda: os.kill(pid, signal.SIGUSR2)).start()
        gdb.execute("continue", to_string=True)
        names: list[str] = []
        frame = gdb.newest_frame()
        while frame is not None and len(names) < 60:
            names.append(_short(frame.name()))
            frame = frame.older()
        if not any(n.endswith("_chunk_kernel::advance") for n in names):
            own["(outside the chunks)"] += 1
            continue
        own[names[0]] += 1
        inclusive.update(set(names))
        chains[" < ".join(names[:3])] += 1
    total = max(sum(own.values()), 1)
    print(f"{total} samples")
    for title, table in (("inclusive", inclusive), ("self", own), ("top three frames", chains)):
        print(f"== {title} (% of samples)")
        for name, count in table.most_common(top + (20 if title == "inclusive" else 0)):
            if title == "inclusive" and _BOILERPLATE.match(name):
                continue
            print(f"{100.0 * count / total:6.1f}  {name}")
    gdb.execute("detach", to_string=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="point_mass", help="a factory of iclsafe.scenarios (default point_mass)")
    parser.add_argument("--mode", default="icl", choices=("robust", "icl", "oracle"))
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--interval", type=float, default=0.013, help="seconds between samples (default 0.013)")
    parser.add_argument("--warm", type=float, default=8.0, help="seconds before the first sample (default 8)")
    parser.add_argument("--top", type=int, default=30, help="rows per table (default 30)")
    args = parser.parse_args(argv)
    gdb = shutil.which("gdb")
    if gdb is None:
        print("profile_steps.py: needs gdb on the PATH", file=sys.stderr)
        return 2
    run = (f"from iclsafe.scenarios import {args.scenario} as make\n"
           f"make(mode={args.mode!r}).run(0.3)\nmake(mode={args.mode!r}).run(1e5)\n")
    child = subprocess.Popen([sys.executable, "-c", run], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(args.warm)
        if child.poll() is not None:
            print(f"profile_steps.py: the run ended early (exit {child.returncode})", file=sys.stderr)
            return 2
        here = Path(__file__).resolve()
        command = (f"python import sys; sys.argv = ['{here}', '--in-gdb', '{args.samples}', '{args.interval}', '{args.top}']")
        out = subprocess.run([gdb, "-p", str(child.pid), "-batch", "-ex", command, "-x", str(here)],
                             capture_output=True, text=True, env={**os.environ, "ICLSAFE_PROFILE_IN_GDB": "1"})
        lines = out.stdout.splitlines()
        start = next((i for i, line in enumerate(lines) if line.endswith(" samples")), None)
        if start is None:
            print(out.stdout[-2000:] + out.stderr[-2000:], file=sys.stderr)
            return 1
        print(f"{args.scenario} ({args.mode}):", "\n".join(lines[start:]), sep="\n")
        return 0
    finally:
        child.kill()
        child.wait()


if __name__ == "__main__":
    if _IN_GDB and len(sys.argv) > 1 and sys.argv[1] == "--in-gdb":
        _sample_in_gdb(int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]))
    else:
        sys.exit(main())
