"""The ready-made scenarios as commands: what ``demos/*.py`` and ``iclsafe run SCENARIO`` run.

Each entry says how to build the scenario from the parsed flags of :func:`iclsafe.cli.build_parser`
(plus its own flags) and what to do after the run; :func:`run_ready_made` hands it to
:func:`iclsafe.cli.run_demo`, so every demo and ``iclsafe run`` share one command line.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from . import mjcf
from .exceptions import ConfigurationError
from .cli import build_parser, config_overrides, run_demo
from .scenarios import (
    GEN3_MODEL,
    LIGHT_ARM_MODEL,
    PANDA_MODEL,
    POINT_MASS_MODEL,
    TWO_LINK_ARM_MODEL,
    Gen3Config,
    LightArmConfig,
    PandaConfig,
    PaperExampleConfig,
    PayloadConfig,
    PointMassConfig,
    RunResult,
    Scenario,
    TwoLinkArmConfig,
    gen3,
    light_arm,
    panda,
    paper_example,
    payload,
    moments_for,
    payload_change,
    point_mass,
    two_link_arm,
)


@dataclass(frozen=True)
class ReadyMade:
    """One ready-made scenario's command.

    Attributes:
        description: One line for ``--help``.
        build: ``build(args, mode) -> Scenario`` from the parsed flags.
        default_duration: Simulated seconds when ``--duration`` is not given.
        default_model: The MJCF ``--model`` defaults to (``None``: the scenario has no MJCF).
        add_arguments: Adds the scenario's own flags to the parser.
        after_run: Called with the flags and the results of a completed run.
        keep_trace: Whether (or, as a function of the flags, when) the runs keep their whole trace.
    """

    description: str
    build: Callable[[argparse.Namespace, str], Scenario]
    default_duration: float
    default_model: str | None = None
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    after_run: Callable[[argparse.Namespace, dict[str, RunResult]], None] | None = None
    keep_trace: Callable[[argparse.Namespace], bool] | bool = False


def _nominal_knows_truth_flag(help_text: str) -> Callable[[argparse.ArgumentParser], None]:
    def add(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--nominal-knows-truth", action="store_true", help=help_text)

    return add


def _build_point_mass(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PointMassConfig(), **config_overrides(args))
    return point_mass(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _build_two_link_arm(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(TwoLinkArmConfig(), **config_overrides(args))
    return two_link_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _build_light_arm(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = config_overrides(args)
    if args.icl_gain is not None and args.icl_rate is None:
        overrides["icl_rate"] = None  # an explicit k_CL replaces the scenario's scale-free rate
    config = replace(LightArmConfig(), **overrides, timestep=args.timestep)
    return light_arm(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _light_arm_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--timestep", type=float, metavar="S", help="physics step [s] instead of the MJCF's 0.02")
    _nominal_knows_truth_flag("the nominal controller uses the true parameters (the filter never does)")(parser)


def _build_panda(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = config_overrides(args)
    if args.icl_gain is not None and args.icl_rate is None:
        overrides["icl_rate"] = None  # an explicit k_CL replaces the scenario's scale-free rate
    config = replace(PandaConfig(), **overrides)
    return panda(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _build_gen3(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = config_overrides(args)
    if args.icl_gain is not None and args.icl_rate is None:
        overrides["icl_rate"] = None  # an explicit k_CL replaces the scenario's scale-free rate
    config = replace(Gen3Config(), **overrides)
    return gen3(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


def _parse_payload(text: str, form: str, example: str) -> list[float]:
    """The numbers of ``MASS@X,Y,Z`` (or ``T:MASS@X,Y,Z``), or an argparse error naming the form."""
    try:
        head, where = text.split("@", 1)
        numbers = [float(x) for x in head.split(":")] + [float(x) for x in where.split(",")]
    except ValueError:
        numbers = []
    if len(numbers) != form.count(",") + form.count(":") + 2 or not all(map(math.isfinite, numbers)):
        raise argparse.ArgumentTypeError(f"payload {text!r} is not of the form {form} (e.g. {example})")
    return numbers


def _payload(text: str) -> tuple[float, tuple[float, float, float]]:
    """``MASS@X,Y,Z`` -> ``(MASS, (X, Y, Z))``."""
    m, x, y, z = _parse_payload(text, "MASS@X,Y,Z", "0.5@0.02,-0.01,0.13")
    return m, (x, y, z)


def _payload_change(text: str) -> tuple[float, float, tuple[float, float, float]]:
    """``T:MASS@X,Y,Z`` -> ``(T, MASS, (X, Y, Z))``."""
    t, m, x, y, z = _parse_payload(text, "T:MASS@X,Y,Z", "15:2.5@0.02,0.04,0.13")
    return t, m, (x, y, z)


def _payload_arguments(parser: argparse.ArgumentParser) -> None:
    _nominal_knows_truth_flag("the nominal controller uses the true parameters (the filter never does)")(parser)
    parser.add_argument(
        "--payload", metavar="MASS@X,Y,Z", type=_payload,
        help="the payload the arm carries: MASS kg with its centre of mass at (X, Y, Z) m in the last link's frame, "
        "its moments those of the default payload per kilogram (default 1.5@0.02,-0.01,0.13)",
    )
    parser.add_argument(
        "--payload-change", metavar="T:MASS@X,Y,Z", type=_payload_change, action="append", default=[],
        help="replace the payload at T seconds by MASS kg with its centre of mass at (X, Y, Z) m in the last link's frame; "
        "repeatable: every change applies, each at its own time (two at the same time are refused)",
    )
    parser.add_argument(
        "--guard-changes", action="store_true",
        help="keep every barrier also on the step where the payload changes unannounced (the filter then keeps "
        "a little farther from its barriers: README, 'An unknown payload')",
    )


def _build_payload(args: argparse.Namespace, mode: str) -> Scenario:
    overrides = config_overrides(args)
    if args.icl_gain is not None and args.icl_rate is None:
        overrides["icl_rate"] = None  # an explicit k_CL replaces the scenario's scale-free rate
    if args.payload is not None:
        overrides["mass"], overrides["com"] = args.payload
        overrides["moments"] = moments_for(PayloadConfig(), args.payload[0])
    if args.guard_changes:
        overrides["guard_changes"] = True
    config = replace(PayloadConfig(), **overrides)
    if args.payload_change and not getattr(args, "payload_changes_added", False):  # (once: build runs per mode)
        times = [time for time, _, _ in args.payload_change]
        twice = sorted({t for t in times if times.count(t) > 1})
        if twice:
            raise ConfigurationError(
                f"--payload-change is given twice for t={twice[0]:g} s; give one payload per time (the changes apply in time order)"
            )
        model = mjcf.load_model(args.model)
        for time, mass, com in args.payload_change:
            args.change = [*args.change, *payload_change(config, time, mass, com, model=model)]
        args.payload_changes_added = True
    return payload(args.model, mode=mode, config=config, solver=args.solver, nominal_knows_truth=args.nominal_knows_truth)


PAPER_TIMES_OF_INTEREST = (7.3, 10.4, 14.0)
PAPER_EARLY, PAPER_LATE = -1.18, -0.014
_paper_built: dict[str, Scenario] = {}


def _build_paper_example(args: argparse.Namespace, mode: str) -> Scenario:
    config = replace(PaperExampleConfig(), **config_overrides(args))
    scenario = paper_example(mode, config, solver=args.solver, nominal_knows_truth=not args.nominal_uses_estimate)
    _paper_built[mode] = scenario
    return scenario


def _paper_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--figures", metavar="DIR", help="write Fig. 1 and Fig. 2 (and, with --compare, a comparison) as PNGs here")
    parser.add_argument(
        "--nominal-uses-estimate", action="store_true",
        help="the nominal controller uses theta_hat instead of the true theta (the paper gives it the truth)",
    )


def paper_headline(result: RunResult) -> tuple[float | None, float | None]:
    """max B over t < 7.3 s and over t >= 10.4 s (the paper's B_1 and B_2 of Section VI).

    From the summary's 0.1 s series: 7.3 s and 10.4 s are bin edges, so this is the max over
    exactly those steps, and it needs no trace in memory.
    """
    return result.summary.peak_between(0.0, 7.3), result.summary.peak_between(10.4)


def _paper_after_run(args: argparse.Namespace, results: dict[str, RunResult]) -> None:
    print()
    print(f"paper's headline   max B, t < 7.3 s      max B, t >= 10.4 s   (paper: {PAPER_EARLY}, {PAPER_LATE})")
    for mode, result in results.items():
        early, late = (float("nan") if x is None else x for x in paper_headline(result))
        print(f"  {mode:8s}         {early:12.5g}          {late:12.5g}")
    if args.figures:
        from .figures import compare_modes, phase_portrait, time_series

        out = Path(args.figures)
        out.mkdir(parents=True, exist_ok=True)
        for mode, result in results.items():
            scenario = _paper_built[mode]
            phase_portrait(scenario, result, out / f"paper_fig1_{mode}.png", times=PAPER_TIMES_OF_INTEREST)
            time_series(scenario, result, out / f"paper_fig2_{mode}.png", times=PAPER_TIMES_OF_INTEREST)
        if len(results) > 1:
            compare_modes(results, out / "paper_compare.png", times=PAPER_TIMES_OF_INTEREST, title="paper example: filter modes")
        print(f"figures written to {out}/")


READY_MADE: dict[str, ReadyMade] = {
    "point_mass": ReadyMade(
        "Planar point mass with unknown mass and dampings under the ICL safety filter.",
        _build_point_mass, 60.0, str(POINT_MASS_MODEL),
        _nominal_knows_truth_flag("the paper's variant: the nominal controller uses the true parameters (the filter never does)"),
    ),
    "two_link_arm": ReadyMade(
        "A planar two-link arm with gravity, unknown mass scale and joint dampings, under the ICL safety filter.",
        _build_two_link_arm, 60.0, str(TWO_LINK_ARM_MODEL),
        _nominal_knows_truth_flag("the nominal controller uses the true parameters (the filter never does)"),
    ),
    "paper_example": ReadyMade(
        "The seed paper's Section VI example (eq. 24-26) through the iclsafe estimator and filter.",
        _build_paper_example, 30.0, None, _paper_arguments, _paper_after_run,
        keep_trace=lambda args: bool(args.figures),  # the figures need every step; the rest streams
    ),
    "light_arm": ReadyMade(
        "A light, heavily damped three-link arm at a 20 ms step (armature, tendon-driven motors, a spring) under the ICL safety filter.",
        _build_light_arm, 30.0, str(LIGHT_ARM_MODEL), _light_arm_arguments,
    ),
    "panda": ReadyMade(
        "A 7-joint arm (Franka Emika Panda, 2 ms, armature and damping as shipped) with unknown mass and three dampings: "
        "a table, a keep-out sphere and every joint limit, under the ICL safety filter.",
        _build_panda, 30.0, str(PANDA_MODEL),
        _nominal_knows_truth_flag("the nominal controller uses the true parameters (the filter never does)"),
    ),
    "gen3": ReadyMade(
        "A 7-joint arm with no armature (Kinova Gen3, 2 ms, no armature and no damping as shipped) with unknown mass and "
        "three dampings: a table, a keep-out sphere and its three joint limits, under the ICL safety filter.",
        _build_gen3, 30.0, str(GEN3_MODEL),
        _nominal_knows_truth_flag("the nominal controller uses the true parameters (the filter never does)"),
    ),
    "payload": ReadyMade(
        "The 7-joint arm carrying an unknown payload (0-3 kg, centre of mass in a 10 cm box): the ten inertial "
        "parameters of its last link and three dampings learnt under the ICL safety filter.",
        _build_payload, 30.0, str(PANDA_MODEL), _payload_arguments,
    ),
}


def run_ready_made(name: str, argv: Sequence[str] | None, *, prog: str | None = None) -> int:
    """Run ready-made scenario ``name`` with command-line flags ``argv``; returns the exit status (see :func:`iclsafe.cli.run_demo`)."""
    spec = READY_MADE[name]
    return run_demo(
        argv,
        prog=prog or f"iclsafe run {name}",
        description=spec.description,
        build=spec.build,
        default_duration=spec.default_duration,
        default_model=spec.default_model,
        add_arguments=spec.add_arguments,
        after_run=spec.after_run,
        keep_trace=spec.keep_trace,
    )


def check_ready_made(name: str, argv: Sequence[str] | None, *, prog: str | None = None) -> int:
    """``iclsafe check NAME [flags]``: the robust start check of ready-made scenario ``name`` (the demo's flags;
    ``--duration`` is the check's, default 1 s). Exit 0 when feasible, 1 when not, 2 on bad input."""
    import sys

    from .exceptions import IclSafeError
    from .scenarios.check import CHECK_DURATION

    spec = READY_MADE[name]
    prog = prog or f"iclsafe check {name}"
    parser = build_parser(prog, f"Robust start check: {spec.description}", CHECK_DURATION, spec.default_model)
    if spec.add_arguments is not None:
        spec.add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        report = spec.build(args, "robust").check(args.duration)
    except IclSafeError as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(report.describe())
    return 0 if report.feasible else 1
