#!/usr/bin/env python3
"""Which compiled functions make the reference counts of a run's steps: NRT_incref and NRT_decref calls per step,
by caller, with and without a meminfo.

Every array Numba holds is counted (``iclsafe/_borrow.py``): each count is an out-of-line call, an atomic add when the
array has a meminfo and a call that returns at once when it has none (a borrowed view). This runs a ready-made
scenario in a child process, writes a perf map of every compiled symbol there (``/tmp/perf-<pid>.map``, which
``perf report`` also reads), attaches gdb after ``--wait`` seconds, counts ``--calls`` calls of the two functions by
the compiled function they return to (``(null)``: no meminfo) and the ``mj_step`` calls meanwhile, and prints the
counts per step; ``--allocations`` counts each array's allocation (``NRT_MemInfo_alloc_aligned``) the same way. gdb stops the child at every call, so the child runs some hundred times slower while counted.
Needs gdb and ptrace (root, or ``kernel.yama.ptrace_scope`` 0); Linux x86-64.

    python benchmarks/refcount_sites.py --scenario point_mass --wait 6 --calls 60000
    python benchmarks/refcount_sites.py --allocations --top 60
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The child: a warm run of the scenario (its kernels loaded), the perf map, then a long run for gdb to sample.
_CHILD = """
import os, sys
from iclsafe.scenarios import {scenario}
{scenario}(mode="icl").run(0.05)
from numba.core.registry import cpu_target
from iclsafe import _numba_lazy
_numba_lazy.parse_all()  # every loaded kernel's names (a warm start notes only the entry points)
engine = cpu_target.target_context.codegen()._engine
found = []
for name in sorted(engine._defined_symbols):
    try:
        address = engine._ee.get_function_address(name)
    except Exception:
        continue
    if address:
        found.append((address, name))
found.sort()
with open(f"/tmp/perf-{{os.getpid()}}.map", "w") as out:
    for (address, name), (following, _) in zip(found, found[1:] + [(found[-1][0] + 4096, "")]):
        out.write(f"{{address:x}} {{min(following - address, 1 << 20):x}} {{name}}\\n")
print("mapped", flush=True)
{scenario}(mode="icl").run(1e4)
"""

_REFCOUNTS = ("NRT_incref", "NRT_decref")

# Run inside gdb (its own Python): breakpoints that count and continue.
_GDB = r"""
import bisect, collections, gdb, sys
SYMBOLS = []
for line in open(MAP):
    address, size, name = line.split(" ", 2)
    SYMBOLS.append((int(address, 16), int(size, 16), name.strip()))
SYMBOLS.sort()
STARTS = [s[0] for s in SYMBOLS]
ADDRESS = {name: address for address, _, name in SYMBOLS}

sys.path.insert(0, BENCHMARKS)
from profile_steps import _short  # Numba's mangled names as module::function

def caller(address):
    i = bisect.bisect_right(STARTS, address) - 1
    if i >= 0 and address < SYMBOLS[i][0] + SYMBOLS[i][1]:
        return _short(SYMBOLS[i][2])
    return hex(address)

COUNTS = {name: collections.Counter() for name in FUNCTIONS}
TOTAL, STEPS = [0], [0]

class Count(gdb.Breakpoint):
    def __init__(self, name):
        address = ADDRESS.get(name) or int(gdb.parse_and_eval(f"(unsigned long)&{name}"))  # a compiled one, or NRT's C
        super().__init__(f"*{address:#x}", internal=True)
        self.kind = name
    def stop(self):
        ret = int(gdb.parse_and_eval("*(unsigned long*)$sp"))
        null = self.kind in COUNTED_ARRAYS and int(gdb.parse_and_eval("$rdi")) == 0
        COUNTS[self.kind][caller(ret) + (" (null)" if null else "")] += 1
        TOTAL[0] += 1
        return TOTAL[0] >= CALLS

class Step(gdb.Breakpoint):
    def stop(self):
        STEPS[0] += 1
        return False

for name in COUNTS:
    Count(name)
Step("mj_step", internal=True)

def report():
    steps = max(STEPS[0], 1)
    print(f"RESULT {TOTAL[0]} calls over {STEPS[0]} mj_step calls")
    for kind, counter in COUNTS.items():
        print(f"RESULT {kind}: {sum(counter.values()) / steps:.0f} per step")
        for name, n in counter.most_common(TOP):
            print(f"RESULT   {n / steps:8.1f}  {name}")
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="point_mass", help="a ready-made scenario (default point_mass)")
    parser.add_argument("--wait", type=float, default=6.0, help="seconds of the long run before gdb attaches (default 6)")
    parser.add_argument("--calls", type=int, default=60000, help="calls to count (default 60000)")
    parser.add_argument("--top", type=int, default=30, help="callers shown per function (default 30)")
    parser.add_argument("--allocations", action="store_true", help="count NRT_MemInfo_alloc_aligned too (an array's allocation)")
    args = parser.parse_args(argv)
    if shutil.which("gdb") is None:
        print("refcount_sites.py: gdb is not installed", file=sys.stderr)
        return 2
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(scenario=args.scenario)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        if child.stdout.readline().strip() != "mapped":
            print("refcount_sites.py: the scenario's run did not start", file=sys.stderr)
            return 1
        time.sleep(args.wait)
        with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as script:
            functions = [*_REFCOUNTS, *(["NRT_MemInfo_alloc_aligned"] if args.allocations else [])]
            script.write(f"MAP = {f'/tmp/perf-{child.pid}.map'!r}\nCALLS = {args.calls}\nTOP = {args.top}\n"
                         f"FUNCTIONS = {functions!r}\nCOUNTED_ARRAYS = {list(_REFCOUNTS)!r}\n"
                         f"BENCHMARKS = {str(Path(__file__).resolve().parent)!r}\n{_GDB}")
        done = subprocess.run(
            ["gdb", "-p", str(child.pid), "-batch", "-ex", f"source {script.name}", "-ex", "continue", "-ex", "python report()"],
            capture_output=True, text=True, timeout=3600, check=False,
        )
        os.unlink(script.name)
        lines = [line[len("RESULT "):] for line in done.stdout.splitlines() if line.startswith("RESULT ")]
        if not lines:
            print(done.stdout[-2000:] + done.stderr[-2000:], file=sys.stderr)
            return 1
        print("\n".join(lines))
        return 0
    finally:
        child.kill()
        child.wait()


if __name__ == "__main__":
    sys.exit(main())
