#!/usr/bin/env python3
"""Every earlier issue's acceptance run in one command, so a change can be checked against them.

Runs the demos as a user does (``--compare``, each scenario at its acceptance duration) and
the light arm at 20 ms and 1 ms, then prints one line per (run, mode) with the numbers the
issues' acceptance lines name: max h, steps with h > 0, infeasible steps, certificate
violations, self-check resets, faults, the final ``||theta_tilde||`` and ``L``.

    python benchmarks/acceptance.py --json out/acceptance.json
    python benchmarks/acceptance.py --json out/after.json --against out/acceptance.json

``--against`` prints the largest relative difference of every number to an earlier run
(the performance work must leave them unchanged to 1e-9 relative where the maths is unchanged).
``--quick`` runs each case for a tenth of its duration (a smoke test, not the acceptance).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CASES: dict[str, tuple[str, float, list[str]]] = {
    "point_mass": ("point_mass.py", 60.0, []),
    "two_link_arm": ("two_link_arm.py", 60.0, []),
    "paper_example": ("paper_example.py", 30.0, []),
    "light_arm_20ms": ("light_arm.py", 30.0, []),
    "light_arm_1ms": ("light_arm.py", 30.0, ["--timestep", "0.001"]),
}
NUMBERS = (
    "max_barrier", "barrier_violation_steps", "infeasible_steps", "bound_violation_steps",
    "fault_steps", "theta_error_final", "theta_bound_final", "lambda_min_final",
)


EXTRA: list[str] = []  # options given to every demo (``--solver NAME``)


def _demo(script: str, args: list[str]) -> dict[str, Any] | None:
    """Run a demo with ``--summary``; its JSON (``None`` if it wrote none)."""
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / "s.json"
        command = [sys.executable, str(ROOT / "demos" / script), *args, *EXTRA, "--summary", str(summary)]
        subprocess.run(command, capture_output=True, text=True)
        return json.loads(summary.read_text()) if summary.exists() else None


def _numbers(s: dict[str, Any]) -> dict[str, Any]:
    row = {key: s.get(key) for key in NUMBERS}
    row["status"] = s.get("status")
    row["stopped_at"] = (s.get("stopped_at") or {}).get("time")
    row["resets"] = len(s.get("certificate_resets", []))
    row["late_max_barrier"] = _late_max(s)
    return row


def run_case(name: str, scale: float) -> dict[str, dict[str, Any]]:
    """One ``--compare`` run of a demo; a mode the comparison did not reach (an earlier mode
    stopped) runs on its own. Per-mode numbers; a stopped mode keeps its status."""
    script, duration, extra = CASES[name]
    common = ["--duration", f"{duration * scale:g}", *extra]
    data = _demo(script, ["--compare", *common]) or {}
    out: dict[str, dict[str, Any]] = {}
    for mode in ("robust", "icl", "oracle"):
        s = data.get(mode) or _demo(script, ["--mode", mode, *common])
        if s is None:
            raise SystemExit(f"{name} [{mode}]: the demo wrote no summary")
        out[mode] = _numbers(s)
    out["ratios"] = data.get("ratios", {})
    return out


def _late_max(summary: dict[str, Any]) -> float | None:
    """``L``: max h over the last third of the run (from the 0.1 s series)."""
    values = summary.get("max_barrier_series", {}).get("values") or []
    tail = [v for v in values[2 * len(values) // 3:] if v is not None]
    return max(tail) if tail else None


def relative_difference(a: Any, b: Any) -> float:
    if a is None or b is None or isinstance(a, str) or isinstance(b, str):
        return 0.0 if a == b else float("inf")
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0 else abs(a - b) / scale


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", type=Path, help="write the numbers here")
    parser.add_argument("--against", type=Path, nargs="+", help="earlier --json files to compare with (later files win)")
    parser.add_argument("--quick", action="store_true", help="a tenth of each duration")
    parser.add_argument("--only", nargs="+", choices=sorted(CASES), help="run only these cases")
    parser.add_argument("--solver", help="the QP solver of every run (default: the filter's default)")
    args = parser.parse_args()
    if args.solver:
        EXTRA[:] = ["--solver", args.solver]
    results = {name: run_case(name, 0.1 if args.quick else 1.0) for name in (args.only or CASES)}
    print(f"{'run':16} {'mode':7} {'max h':>12} {'L':>12} {'h>0':>5} {'infeas':>6} {'cert':>5} {'resets':>6} {'faults':>6} {'|err| final':>11}  status")
    for name, modes in results.items():
        for mode, r in modes.items():
            if mode == "ratios":
                continue
            stop = "" if r["status"] == "completed" else f" at {r['stopped_at']:.3f} s"
            print(
                f"{name:16} {mode:7} {r['max_barrier']:12.6g} {r['late_max_barrier'] or float('nan'):12.6g} {r['barrier_violation_steps']:5d} "
                f"{r['infeasible_steps']:6d} {r['bound_violation_steps']:5d} {r['resets']:6d} {r['fault_steps']:6d} "
                f"{r['theta_error_final'] if r['theta_error_final'] is not None else float('nan'):11.3g}  {r['status']}{stop}"
            )
        if modes.get("ratios"):
            print(f"{'':16} ratios  " + ", ".join(f"{k} = {v:.8g}" for k, v in modes["ratios"].items()))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
    if args.against:
        before: dict[str, Any] = {}
        for path in args.against:
            for name, modes in json.loads(path.read_text()).items():
                before.setdefault(name, {}).update(modes)
        print(f"\nagainst {', '.join(map(str, args.against))}: numbers that differ by more than 1e-9 relative")
        changed = 0
        for name, modes in results.items():
            for mode, r in modes.items():
                if mode == "ratios":
                    continue
                for key, value in r.items():
                    old = before.get(name, {}).get(mode, {}).get(key)
                    d = relative_difference(value, old)
                    if d > 1e-9:
                        changed += 1
                        print(f"  {name}/{mode}/{key}: {old} -> {value} (relative {d:.2g})")
        print(f"  {changed} changed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
