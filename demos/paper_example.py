#!/usr/bin/env python3
"""The seed paper's Section VI example (eq. 24-26) through the iclsafe estimator and filter.

    python demos/paper_example.py                        # icl, 30 s
    python demos/paper_example.py --compare --figures docs/figures
    python demos/paper_example.py --mode robust --summary out/paper_robust.json

Prints the paper's headline numbers (max B before 7.3 s and after 10.4 s) next to the
usual summary; --figures DIR writes Fig. 1 (phase portrait) and Fig. 2 (inputs,
estimation error and bound, barriers) as PNGs.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from iclsafe.cli import config_overrides, run_demo
from iclsafe.scenarios import PaperExampleConfig, RunResult, Scenario, paper_example

TIMES_OF_INTEREST = (7.3, 10.4, 14.0)
PAPER_EARLY, PAPER_LATE = -1.18, -0.014
_built: dict[str, Scenario] = {}


def build(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PaperExampleConfig(), **config_overrides(args))
    scenario = paper_example(mode, config, solver=args.solver, nominal_knows_truth=not args.nominal_uses_estimate)
    _built[mode] = scenario
    return scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--figures", metavar="DIR", help="write Fig. 1 and Fig. 2 (and, with --compare, a comparison) as PNGs here")
    parser.add_argument(
        "--nominal-uses-estimate", action="store_true",
        help="the nominal controller uses theta_hat instead of the true theta (the paper gives it the truth)",
    )


def headline(result: RunResult) -> tuple[float | None, float | None]:
    """max B over t < 7.3 s and over t >= 10.4 s (the paper's B_1 and B_2 of Section VI).

    From the summary's 0.1 s series: 7.3 s and 10.4 s are bin edges, so this is the max over
    exactly those steps, and it needs no trace in memory.
    """
    return result.summary.peak_between(0.0, 7.3), result.summary.peak_between(10.4)


def after_run(args: argparse.Namespace, results: dict[str, RunResult]) -> None:
    print()
    print(f"paper's headline   max B, t < 7.3 s      max B, t >= 10.4 s   (paper: {PAPER_EARLY}, {PAPER_LATE})")
    for mode, result in results.items():
        early, late = (float("nan") if x is None else x for x in headline(result))
        print(f"  {mode:8s}         {early:12.5g}          {late:12.5g}")
    if args.figures:
        from iclsafe.figures import compare_modes, phase_portrait, time_series

        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        for mode, result in results.items():
            scenario = _built[mode]
            phase_portrait(scenario, result, out / f"paper_fig1_{mode}.png", times=TIMES_OF_INTEREST)
            time_series(scenario, result, out / f"paper_fig2_{mode}.png", times=TIMES_OF_INTEREST)
        if len(results) > 1:
            compare_modes(results, out / "paper_compare.png", times=TIMES_OF_INTEREST, title="paper example: filter modes")
        print(f"figures written to {out}/")


def main(argv: list[str] | None = None) -> int:
    return run_demo(
        argv,
        prog="paper_example.py",
        description=__doc__.splitlines()[0],
        build=build,
        default_duration=30.0,
        add_arguments=add_arguments,
        after_run=after_run,
        keep_trace=lambda args: bool(args.figures),  # the figures need every step; the rest streams
    )


if __name__ == "__main__":
    sys.exit(main())
