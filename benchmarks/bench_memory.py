#!/usr/bin/env python3
"""Peak memory of long point-mass runs: does it grow with the simulated duration?

Runs ``demos/point_mass.py --duration D`` in a fresh process for each duration (default
10 min and 1 h simulated, 0.6 M and 3.6 M physics steps), once without and once with
``--rrd``, and reads each child's peak resident set size from ``os.wait4`` (the kernel's
``ru_maxrss`` of that one process, as ``/usr/bin/time -v`` reports it).

Targets (issue 9): for each of with/without ``--rrd``, the peak RSS of the longest run
within 10 % of the shortest's, and every peak under 500 MB.

    python benchmarks/bench_memory.py                       # 600 s and 3600 s, ~20 min wall
    python benchmarks/bench_memory.py --durations 60 360    # a quick look
    python benchmarks/bench_memory.py --json out/bench_memory.json

The recordings go to a temporary directory (about 0.6 kB per step: ~2.2 GB for 1 h) and
are deleted after their size is noted, unless ``--keep DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Any
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "demos" / "point_mass.py"
LIMIT_MB = 500.0
GROWTH_LIMIT = 0.10


def measure(duration: float, record: bool, workdir: Path, keep: Path | None) -> dict:
    """One demo run in a fresh interpreter: its peak RSS [MB], exit status, summary and recording size."""
    tag = f"pm_{duration:g}s{'_rrd' if record else ''}"
    summary = workdir / f"{tag}.json"
    rrd = (keep or workdir) / f"{tag}.rrd"
    cmd = [sys.executable, str(DEMO), "--duration", f"{duration:g}", "--summary", str(summary)]
    if record:
        cmd += ["--rrd", str(rrd)]
    with open(workdir / f"{tag}.log", "w") as log:
        start = time.perf_counter()
        child = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - start
    data = json.loads(summary.read_text()) if summary.exists() else {}
    size = rrd.stat().st_size if record and rrd.exists() else None
    if record and keep is None and rrd.exists():
        rrd.unlink()
    return {
        "duration_s": duration,
        "record": record,
        "exit_status": child.returncode,
        "peak_rss_mb": usage.ru_maxrss / 1024.0,  # Linux reports kB
        "steps": data.get("steps"),
        "status": data.get("status"),
        "wall_s": wall,
        "us_per_step": data.get("us_per_step"),
        "rrd_bytes": size,
        "rrd_bytes_per_step": size / data["steps"] if size and data.get("steps") else None,
        "command": " ".join(cmd[1:]),
    }


def verdict(rows: list[dict]) -> dict:
    """Growth from the shortest to the longest run, per recording setting, and the limits."""
    out = {}
    for record in (False, True):
        picked = sorted((r for r in rows if r["record"] is record), key=lambda r: r["duration_s"])
        if len(picked) < 2:
            continue
        growth = picked[-1]["peak_rss_mb"] / picked[0]["peak_rss_mb"] - 1.0
        out["with_rrd" if record else "without_rrd"] = {
            "growth": growth,
            "within_10_percent": abs(growth) <= GROWTH_LIMIT,
            "max_peak_rss_mb": max(r["peak_rss_mb"] for r in picked),
            "under_500_mb": all(r["peak_rss_mb"] < LIMIT_MB for r in picked),
            "all_completed": all(r["exit_status"] == 0 and r["status"] == "completed" for r in picked),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=float, nargs="+", default=[600.0, 3600.0], metavar="S", help="simulated seconds (default: 600 3600)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--keep", metavar="DIR", help="keep the recordings in DIR")
    parser.add_argument("--no-rrd", action="store_true", help="only the runs without a recording")
    args = parser.parse_args(argv)
    keep = Path(args.keep) if args.keep else None
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_memory_") as tmp:
        for record in (False,) if args.no_rrd else (False, True):
            for duration in args.durations:
                row = measure(duration, record, Path(tmp), keep)
                rows.append(row)
                print(
                    f"{duration:8g} s  rrd={'yes' if record else 'no ':3s}  peak RSS {row['peak_rss_mb']:7.1f} MB  "
                    f"steps {row['steps']}  exit {row['exit_status']}  {row['wall_s']:.0f} s wall"
                    + (f"  rrd {row['rrd_bytes'] / 1e6:.0f} MB ({row['rrd_bytes_per_step']:.0f} B/step)" if row["rrd_bytes"] else ""),
                    flush=True,
                )
    result: dict[str, Any] = {"runs": rows, "verdict": verdict(rows), "limits": {"peak_rss_mb": LIMIT_MB, "growth": GROWTH_LIMIT}}
    for name, v in result["verdict"].items():
        print(
            f"{name}: growth {100 * v['growth']:+.1f} % (limit 10 %), max peak {v['max_peak_rss_mb']:.0f} MB (limit 500), "
            f"{'OK' if v['within_10_percent'] and v['under_500_mb'] and v['all_completed'] else 'NOT MET'}"
        )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    ok = all(v["within_10_percent"] and v["under_500_mb"] and v["all_completed"] for v in result["verdict"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
