#!/usr/bin/env python3
"""The transported-set bound against eq. 17 on every row and step of real runs (issue 10).

For each scenario the icl filter runs with the transported-set bound; on every QP it builds,
the bound it used is compared with eq. 17 at the same estimate and certificate, and with the
true term ``phi^T theta_true``:

- soundness: ``phi^T theta_true <= bound`` (exceptions counted, expected 0);
- never looser: ``bound <= eq. 17`` (exceptions counted, expected 0);
- tightness: mean over rows and steps of ``(eq17 - bound) / (eq17 - phi^T theta_true)``
  (0: no tighter, 1: exact), over the rows where eq. 17 is not already exact.

Then the paper example's early (t < 7.3 s) and late (t >= 10.4 s) max B under both bounds,
and a weakly exciting run (see ``--weak``) where the tighter bound lets L come closer to
the oracle's.

    python benchmarks/bound_tightness.py --json out/bound_tightness.json
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np

from iclsafe.filter import icl_bound
from iclsafe.scenarios import (
    PaperExampleConfig,
    PointMassConfig,
    Scenario,
    paper_example,
    point_mass,
    two_link_arm,
)


def measure(scenario: Scenario, duration: float) -> dict[str, float | None]:
    """Run ``scenario`` (icl, transported bound) and compare its bounds with eq. 17 on every built QP."""
    filt = scenario.loop.safety_filter
    build = filt.build
    stats = {"rows": 0, "unsound": 0, "looser": 0, "tightness_sum": 0.0, "tightness_rows": 0}

    def spy(rows, u_nom, theta_hat, theta_ub, **kwargs):  # type: ignore[no-untyped-def]
        problem = build(rows, u_nom, theta_hat, theta_ub, **kwargs)
        truth_vec = scenario.loop.plant.true_theta()
        truth = rows.phi @ truth_vec
        paper = icl_bound(rows.phi, filt.parameter_set, theta_hat, theta_ub)
        bound = problem.theta_con
        scale = 1e-9 * (1.0 + np.abs(truth))
        stats["rows"] += truth.size
        stats["unsound"] += int(np.count_nonzero(truth > bound + scale))
        stats["looser"] += int(np.count_nonzero(bound > paper + 1e-12 * (1.0 + np.abs(paper))))
        gap = paper - truth
        open_rows = gap > 1e-9 * (1.0 + np.abs(truth))
        if open_rows.any():
            stats["tightness_sum"] += float(np.sum((paper - bound)[open_rows] / gap[open_rows]))
            stats["tightness_rows"] += int(open_rows.sum())
        return problem

    filt.build = spy  # type: ignore[method-assign]
    try:
        summary = scenario.run(duration, keep_trace=False).summary
    finally:
        del filt.build
    return {
        "rows": stats["rows"],
        "unsound": stats["unsound"],
        "looser_than_eq17": stats["looser"],
        "mean_tightening": stats["tightness_sum"] / max(stats["tightness_rows"], 1),
        "L": summary.late_peak(),
        "resets": len(summary.certificate_resets),
    }


def _g(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.5g}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="PATH", help="write the numbers here")
    parser.add_argument("--quick", action="store_true", help="short runs (a smoke test)")
    args = parser.parse_args(argv)
    d = 0.2 if args.quick else 1.0
    out: dict[str, object] = {}
    out["point_mass"] = measure(point_mass(mode="icl"), 60.0 * d)
    out["two_link_arm"] = measure(two_link_arm(mode="icl"), 60.0 * d)
    out["paper_example"] = measure(paper_example("icl"), 30.0 * d)
    for name in ("point_mass", "two_link_arm", "paper_example"):
        r = out[name]
        print(f"{name:14s} rows {r['rows']:9d}  unsound {r['unsound']}  looser than eq. 17 {r['looser_than_eq17']}  "  # type: ignore[index]
              f"mean tightening {r['mean_tightening']:.3f}  resets {r['resets']}")  # type: ignore[index]
    # The paper example's headline under both bounds.
    heads = {}
    for bound in ("paper", "transported"):
        result = paper_example("icl", replace(PaperExampleConfig(), icl_bound=bound)).run(30.0 * d)
        s = result.summary
        heads[bound] = {"early_max_B": s.peak_between(0.0, 7.3), "late_max_B": s.peak_between(10.4)}
        print(f"paper example, {bound:11s} bound: max B t < 7.3 s = {_g(heads[bound]['early_max_B'])}, "
              f"t >= 10.4 s = {_g(heads[bound]['late_max_B'])}")
    out["paper_headline"] = heads
    # A weakly exciting reference: the point mass whose ellipse barely moves in y (radius 0.15 m
    # instead of 1.05), with a slow gain (k_CL 0.2 instead of 10): the y-damping is excited far
    # less than the mass and the x-damping, so theta_UB (set by the least-excited direction) is
    # still 0.1 at the end while the rows' terms along the well-excited ones are known.
    weak = replace(PointMassConfig(), reference_radii=(1.25, 0.15), icl_gain=0.2)
    Ls = {}
    for mode, bound in (("icl", "paper"), ("icl", "transported"), ("oracle", "transported"), ("robust", "transported")):
        s = point_mass(mode=mode, config=replace(weak, icl_bound=bound)).run(60.0 * d).summary
        Ls[f"{mode}_{bound}"] = s.late_peak()
    out["weak_excitation"] = Ls
    print(
        f"weak excitation (point mass, y-radius 0.15 m, k_CL 0.2): L icl/eq.17 = {_g(Ls['icl_paper'])}, "
        f"icl/transported = {_g(Ls['icl_transported'])}, oracle = {_g(Ls['oracle_transported'])}, robust = {_g(Ls['robust_transported'])}"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
