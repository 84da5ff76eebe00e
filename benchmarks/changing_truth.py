#!/usr/bin/env python3
"""Changes of the truth mid-run: icl with and without the self-check, robust, oracle (issue 10).

The point mass picks up a load at 20 s (mass 1.5 -> 2.6 kg) and its x-damping changes at 40 s
(0.8 -> 1.4 N s/m); the two-link arm's elbow damping changes at 30 s (0.2 -> 0.6 N m s/rad).
For each run: max h, the worst h in the 50 ms after each change, steps with h > 0, infeasible
steps, certificate violations (steps with ||theta_tilde|| > theta_UB against the truth in effect),
self-check resets with their delay after the change, and how long ||theta_tilde|| takes to fall
below 1e-6 times its value just after each change.

    python benchmarks/changing_truth.py --json out/changing_truth.json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import Any

import numpy as np

from iclsafe.scenarios import PointMassConfig, TwoLinkArmConfig, point_mass, two_link_arm
from iclsafe.simulation import TruthChange

CASES: dict[str, tuple[Any, Any, list[TruthChange], float]] = {
    "point_mass": (point_mass, PointMassConfig(), [TruthChange(20.0, "mass", 2.6), TruthChange(40.0, "damping_x", 1.4)], 60.0),
    "two_link_arm": (two_link_arm, TwoLinkArmConfig(), [TruthChange(30.0, "damping_elbow", 0.6)], 60.0),
}
VARIANTS = (("icl", True), ("icl", False), ("robust", True), ("oracle", True))


def run(name: str, mode: str, self_check: bool, scale: float) -> dict[str, Any]:
    build, config, changes, duration = CASES[name]
    changes = [TruthChange(c.time * scale, c.name, c.value) for c in changes]
    result = build(mode=mode, config=replace(config, self_check=self_check)).run(duration * scale, keep_trace=True, changes=changes)
    s, trace = result.summary, result.trace
    dt, n = s.physics_dt, trace.steps
    error = np.linalg.norm(trace.theta_hat[:n] - trace.theta_true[:n], axis=1)
    per_change = []
    for change in s.truth_changes:
        k = change["step"]
        after = [e["time"] - change["time"] for e in s.certificate_resets if e["step"] >= k]
        base = error[k + 1] if k + 1 < n else float("nan")
        back = np.flatnonzero(error[k + 1 :] < 1e-6 * base)
        per_change.append({
            "change": f"{change['time']:g} s: {change['name']} -> {change['value']:g}",
            "worst_h_50ms": float(trace.h[k : k + round(0.05 / dt)].max()),
            "detected_after_s": after[0] if after else None,
            "error_just_after": float(base),
            "recovered_after_s": float((back[0] + 1) * dt) if back.size else None,
        })
    return {
        "mode": mode, "self_check": self_check, "max_h": s.max_barrier, "violation_steps": s.barrier_violation_steps,
        "infeasible_steps": s.infeasible_steps, "certificate_violations": s.bound_violation_steps,
        "resets": len(s.certificate_resets), "L": s.late_peak(), "changes": per_change,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="PATH")
    parser.add_argument("--quick", action="store_true", help="runs of a tenth of the length (a smoke test)")
    args = parser.parse_args(argv)
    out: dict[str, Any] = {}
    for name in CASES:
        out[name] = [run(name, mode, check, 0.1 if args.quick else 1.0) for mode, check in VARIANTS]
        for r in out[name]:
            label = f"{r['mode']}{'' if r['self_check'] else ' (no self-check)'}"
            print(f"{name:13s} {label:22s} max h {r['max_h']:.4g}  h>0 {r['violation_steps']}  infeasible {r['infeasible_steps']}  "
                  f"cert. violations {r['certificate_violations']}  resets {r['resets']}")
            for c in r["changes"]:
                print(f"{'':36s}{c['change']}: worst h 50 ms {c['worst_h_50ms']:.4g}, detected after {c['detected_after_s']}, "
                      f"recovered after {c['recovered_after_s']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
