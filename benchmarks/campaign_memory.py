#!/usr/bin/env python3
"""The campaign driver's memory for a very large campaign: its peak RSS before the first result.

Starts ``iclsafe campaign point_mass --episodes N --modes ...`` (default 10^6 units: 10^6 episodes in
mode icl) in a fresh process, waits until its first row is on disk (the first part file), reads the
driver's peak resident set size (``VmHWM`` in ``/proc/PID/status``: the driver only, not its
workers), then stops it with SIGTERM (the campaign consolidates the rows it has and exits 143).

Target (issue 17): under 200 MiB for 10^6 units. Before, the driver kept ~2.4 kB per unit
(~2.2 GiB for 10^6).

    python benchmarks/campaign_memory.py                                  # 10^6 units
    python benchmarks/campaign_memory.py --episodes 1000000 --modes icl robust oracle   # 3 x 10^6
    python benchmarks/campaign_memory.py --json out/campaign_memory.json

Linux only (``/proc``).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LIMIT_MIB = 200.0


def status_kib(pid: int, key: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def measure(episodes: int, modes: list[str], workers: int, duration: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        results = Path(tmp) / "big.parquet"
        cmd = [sys.executable, "-m", "iclsafe.command", "campaign", "point_mass", "--episodes", str(episodes), "--modes", *modes,
               "--duration", f"{duration:g}", "--workers", str(workers), "--results", str(results), "--no-progress"]
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        parts = results.with_name(results.name + ".parts")
        peak = None
        while proc.poll() is None:
            peak = status_kib(proc.pid, "VmHWM") or peak
            if parts.is_dir() and any(parts.glob("part-*.parquet")):
                break
            time.sleep(0.02)
        peak = status_kib(proc.pid, "VmHWM") or peak
        first_row_s = time.perf_counter() - start
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=300)
        return {
            "units": episodes * len(modes), "episodes": episodes, "modes": modes, "workers": workers,
            "peak_rss_mib_before_first_row": None if peak is None else peak / 1024, "first_row_after_s": first_row_s,
            "exit_status": proc.returncode, "stderr_last_line": (err.strip().splitlines() or [""])[-1],
        }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=1_000_000)
    parser.add_argument("--modes", nargs="+", default=["icl"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--json", metavar="PATH")
    args = parser.parse_args()
    r = measure(args.episodes, args.modes, args.workers, args.duration)
    peak = r["peak_rss_mib_before_first_row"]
    ok = peak is not None and peak < LIMIT_MIB
    print(f"{r['units']} units ({r['episodes']} episodes x {len(r['modes'])} modes), {r['workers']} workers: driver peak RSS before the "
          f"first row {peak:.1f} MiB (limit {LIMIT_MIB:g} MiB: {'met' if ok else 'NOT met'}); first row after {r['first_row_after_s']:.1f} s; "
          f"SIGTERM -> exit {r['exit_status']}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
