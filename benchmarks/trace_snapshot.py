#!/usr/bin/env python3
"""Traces of eight reference runs, saved, or compared with the traces another checkout saved.

A refactor of the per-step code must leave the closed loop's numbers as they were. This runs the eight runs
(point mass in icl, robust and oracle; the two-link arm, the 7-joint arm, the paper example and the light arm in
icl; the point mass with a truth change), keeps every trace column but the wall times, and either saves them::

    git worktree add /tmp/old <commit> && (cd /tmp/old && python benchmarks/trace_snapshot.py --save /tmp/old.npz)

or compares this checkout's with a saved file, per run and column, as the largest
``|a - b| / max(|a|, |b|, 1e-300)`` (0 where equal to the bit)::

    python benchmarks/trace_snapshot.py --compare /tmp/old.npz
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's iclsafe, wherever it runs from

from iclsafe.scenarios import Scenario, light_arm, panda, paper_example, point_mass, two_link_arm  # noqa: E402
from iclsafe.simulation import TruthChange  # noqa: E402

COLUMNS = ("q", "v", "points", "reference", "u_nom", "u", "h", "psi", "theta_con", "slack", "theta_hat", "theta_ub", "lambda_min",
           "theta_true", "active", "infeasible", "fault", "reset")
RUNS: dict[str, tuple[Callable[[], Scenario], dict]] = {  # type: ignore[type-arg]
    "point_mass_icl": (lambda: point_mass(mode="icl"), {}),
    "point_mass_robust": (lambda: point_mass(mode="robust"), {}),
    "point_mass_oracle": (lambda: point_mass(mode="oracle"), {}),
    "two_link_arm": (lambda: two_link_arm(mode="icl"), {}),
    "panda": (lambda: panda(mode="icl"), {}),
    "paper_example": (lambda: paper_example("icl"), {}),
    "light_arm": (lambda: light_arm(mode="icl"), {}),
    "truth_change": (lambda: point_mass(mode="icl"), {"changes": [TruthChange(8.0, "mass", 2.6)]}),
}


def traces(duration: float, names: list[str]) -> dict[str, np.ndarray]:
    """``{run/column: array}`` of the written rows of each run."""
    out: dict[str, np.ndarray] = {}
    for name in names:
        make, extra = RUNS[name]
        length = max(duration, 8.5) if name == "truth_change" else duration
        started = time.perf_counter()
        result = make().run(length, keep_trace=True, **extra)
        trace = result.trace
        assert trace is not None
        for column in COLUMNS:
            out[f"{name}/{column}"] = np.asarray(getattr(trace, column)[: trace.steps])
        print(f"{name:20s} {trace.steps:6d} steps  {result.summary.status:10s} {time.perf_counter() - started:7.1f} s wall", flush=True)
    return out


def compare(mine: dict[str, np.ndarray], theirs: dict[str, np.ndarray]) -> float:
    """Prints the largest relative difference per run (and its column); returns the largest of all."""
    worst_all = 0.0
    for name in sorted({key.split("/")[0] for key in mine}):
        worst, where = 0.0, "-"
        for column in COLUMNS:
            a, b = mine[f"{name}/{column}"].astype(float), theirs[f"{name}/{column}"].astype(float)
            if a.shape != b.shape:
                worst, where = np.inf, f"{column} shape {a.shape} vs {b.shape}"
                break
            same = (a == b) | (np.isnan(a) & np.isnan(b))
            if same.all():
                continue
            size = np.maximum(np.maximum(np.abs(a), np.abs(b)), 1e-300)
            rel = float(np.max(np.where(same, 0.0, np.abs(a - b) / size)))
            if rel > worst:
                worst, where = rel, f"{column} (first at row {int(np.argmin(same.all(axis=tuple(range(1, a.ndim)))) if a.ndim > 1 else int(np.argmin(same)))})"
        print(f"{name:20s} worst relative difference {worst:.3g}  {where}")
        worst_all = max(worst_all, worst)
    return worst_all


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10; the truth change at least 8.5)")
    parser.add_argument("--runs", nargs="+", default=list(RUNS), choices=list(RUNS))
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, help="write the traces to this .npz")
    group.add_argument("--compare", type=Path, help="compare with the traces in this .npz")
    args = parser.parse_args(argv)
    mine = traces(args.duration, args.runs)
    if args.save is not None:
        np.savez_compressed(args.save, **mine)  # type: ignore[arg-type]
        print(f"saved {len(mine)} arrays to {args.save}")
        return 0
    with np.load(args.compare) as saved:
        theirs = {key: saved[key] for key in saved.files}
    worst = compare(mine, {k: v for k, v in theirs.items() if k.split("/")[0] in args.runs})
    print(f"largest relative difference over every run: {worst:.3g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
