"""The command line shared by the demos (``demos/*.py``).

Every demo takes the same flags, prints a short human summary and writes the JSON
run summary. Errors from iclsafe are printed as one line and the process exits
with status 2, without a traceback; files already written are kept.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .exceptions import ConfigurationError, IclSafeError
from .filter import Mode
from .scenarios import RunResult, Scenario
from .simulation import RunSummary, write_json

MODES = [m.value for m in Mode]
COMPARE_ORDER = ["robust", "icl", "oracle"]

Builder = Callable[[argparse.Namespace, str], Scenario]


def build_parser(prog: str, description: str, default_duration: float, default_model: str | None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--mode", choices=MODES, default="icl", help="how the filter bounds the unknown terms (default: icl)")
    parser.add_argument("--duration", type=float, default=default_duration, metavar="S", help=f"simulated seconds (default: {default_duration:g})")
    if default_model is not None:
        parser.add_argument("--model", default=default_model, metavar="PATH", help=f"MJCF of the same structure (default: {default_model})")
    parser.add_argument("--rrd", metavar="PATH", help="record every physics step to this Rerun file (with --compare: PATH_<mode>.rrd)")
    parser.add_argument("--summary", metavar="PATH", help="write the JSON run summary here")
    parser.add_argument("--compare", action="store_true", help="run robust, icl and oracle on the same scenario, side by side")
    parser.add_argument("--solver", default="piqp", help="QP solver: piqp (persistent, default) or any qpsolvers name")
    tuning = parser.add_argument_group("estimator and initial state (defaults: the scenario's)")
    tuning.add_argument("--icl-gain", type=float, metavar="K", help="adaptation gain k_CL > 0")
    tuning.add_argument(
        "--icl-rate", type=float, metavar="R",
        help="scale-free gain instead [1/s]: k_CL = R N / lambda_max(S), the same setting for a light or a heavy model",
    )
    tuning.add_argument("--window", type=float, metavar="S", help="ICL integration window Delta t [s], a multiple of the physics step")
    tuning.add_argument("--sample-period", type=float, metavar="S", help="ICL sampling period T_s [s], a multiple of the physics step")
    tuning.add_argument("--theta-hat-0", type=float, nargs="+", metavar="V", help="initial estimate (must lie in Theta)")
    tuning.add_argument("--initial-q", type=float, nargs="+", metavar="Q", help="initial configuration, at rest (must be in the safe set)")
    return parser


def config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario-config fields set on the command line (``--icl-gain`` -> ``icl_gain`` ...)."""
    fields = ("icl_gain", "icl_rate", "window", "sample_period", "theta_hat_0", "initial_q")
    out: dict[str, Any] = {}
    for name in fields:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = tuple(value) if isinstance(value, list) else value
    return out


def _fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def describe(summary: RunSummary) -> str:
    """A few human lines about one run."""
    s = summary
    theta = ", ".join(
        f"{n} {_fmt(a)} -> {_fmt(b)} (true {_fmt(t)})"
        for n, a, b, t in zip(s.theta_names, s.theta_hat_initial, s.theta_hat_final, s.theta_true)
    )
    lines = [
        f"{s.scenario} [{s.mode}]  {s.duration:g} s, {s.steps} steps of {s.physics_dt * 1e3:g} ms, "
        f"{s.us_per_step:.0f} us/step ({s.wall_time_s:.1f} s wall)",
        f"  safety    max h = {s.max_barrier:.5g} ({s.barrier_violation_steps} steps with h > 0), "
        f"infeasible steps {s.infeasible_steps}, filter active {100 * s.filter_active_fraction:.0f}% of steps",
        f"  learning  ||theta_tilde|| {_fmt(s.theta_error_initial)} -> {_fmt(s.theta_error_final)}, "
        f"theta_UB final {_fmt(s.theta_bound_final)}, certificate violated on {s.bound_violation_steps} steps",
        f"  theta     {theta}",
        f"  late peak L = max h over the last third = {s.late_peak():.5g}",
    ]
    if s.recording:
        lines.append(f"  recording {s.recording}  (open with: rerun {s.recording})")
    return "\n".join(lines)


def compare_table(summaries: dict[str, RunSummary]) -> str:
    """The modes side by side, and the two ratios of the paper's effect."""
    modes = [m for m in COMPARE_ORDER if m in summaries]
    rows: list[tuple[str, Callable[[RunSummary], Any]]] = [
        ("max h", lambda s: f"{s.max_barrier:.5g}"),
        ("L (max h, last third)", lambda s: f"{s.late_peak():.5g}"),
        ("steps with h > 0", lambda s: s.barrier_violation_steps),
        ("infeasible steps", lambda s: s.infeasible_steps),
        ("certificate violations", lambda s: s.bound_violation_steps),
        ("||theta_tilde|| final", lambda s: _fmt(s.theta_error_final)),
        ("theta_UB final", lambda s: _fmt(s.theta_bound_final)),
        ("filter active", lambda s: f"{100 * s.filter_active_fraction:.0f}%"),
        ("us / step", lambda s: f"{s.us_per_step:.0f}"),
    ]
    width = max(len(r[0]) for r in rows) + 2
    out = ["".ljust(width) + "".join(m.rjust(14) for m in modes)]
    for label, get in rows:
        out.append(label.ljust(width) + "".join(str(get(summaries[m])).rjust(14) for m in modes))
    ratios = compare_ratios(summaries)
    if ratios:
        out.append("")
        out.append(
            "paper's effect: L_robust / L_icl = {robust_over_icl:.3g} (icl runs closer to the boundary), "
            "L_icl / L_oracle = {icl_over_oracle:.8f} (icl approaches the filter that knows theta)".format(**ratios)
        )
    return "\n".join(out)


def compare_ratios(summaries: dict[str, RunSummary]) -> dict[str, float]:
    if not all(m in summaries for m in COMPARE_ORDER):
        return {}
    L = {m: summaries[m].late_peak() for m in COMPARE_ORDER}
    return {"robust_over_icl": L["robust"] / L["icl"], "icl_over_oracle": L["icl"] / L["oracle"]}


def _rrd_for(base: str | None, mode: str, compare: bool) -> str | None:
    if base is None:
        return None
    if not compare:
        return base
    p = Path(base)
    return str(p.with_name(f"{p.stem}_{mode}{p.suffix or '.rrd'}"))


def run_demo(
    argv: Sequence[str] | None,
    *,
    prog: str,
    description: str,
    build: Builder,
    default_duration: float,
    default_model: str | None = None,
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None,
    after_run: Callable[[argparse.Namespace, dict[str, RunResult]], None] | None = None,
) -> int:
    """Parse flags, run the scenario (or all modes with ``--compare``), report. Returns the exit status."""
    parser = build_parser(prog, description, default_duration, default_model)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        for target in (args.summary, args.rrd):
            if target:
                if Path(target).is_dir():
                    raise ConfigurationError(f"{target!r} is a directory; give a file name")
                Path(target).parent.mkdir(parents=True, exist_ok=True)
        modes = COMPARE_ORDER if args.compare else [args.mode]
        results: dict[str, RunResult] = {}
        for mode in modes:
            scenario = build(args, mode)
            result = scenario.run(args.duration, rrd=_rrd_for(args.rrd, mode, args.compare))
            results[mode] = result
            print(describe(result.summary), flush=True)
        summaries = {m: r.summary for m, r in results.items()}
        if args.compare:
            print()
            print(compare_table(summaries))
        if args.summary:
            payload: Any = summaries[args.mode].to_dict() if not args.compare else {
                **{m: s.to_dict() for m, s in summaries.items()},
                "ratios": compare_ratios(summaries),
            }
            write_json(payload, args.summary)
            print(f"summary written to {args.summary}")
        if after_run is not None:
            after_run(args, results)
    except IclSafeError as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{prog}: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (recordings written so far are kept)", file=sys.stderr)
        return 130
    return 0
