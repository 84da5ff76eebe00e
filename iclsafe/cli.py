"""The command line shared by the demos (``demos/*.py``).

Every demo takes the same flags, prints a short human summary and writes the JSON
run summary. Errors from iclsafe are printed as one line and the process exits
with status 2, without a traceback; files already written are kept.

Every run that started leaves its summary (``--summary``), however it ended:

- completed: exit 0;
- SIGINT or SIGTERM: the run stops at the next physics step, the recording is finalised
  (complete and verifiable, up to that step), the summary says ``status: "interrupted"``;
  exit 130 (SIGINT) or 143 (SIGTERM). A second signal during the run forces the stop;
- an error during the run (e.g. a constraint becoming active): ``status: "stopped"``
  with the message as ``stop_reason``, the one-line error, exit 2;
- with ``--compare`` the JSON is rewritten after each mode, so the finished modes (and
  the one that was stopped, with its status) are kept.

Outputs are checked before anything runs (writable, not a directory, ``--rrd`` and
``--summary`` distinct); an existing recording is only replaced by a run that got past
its first step.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import sys
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from . import startup
from .arguments import Parser
from .exceptions import ConfigurationError, IclSafeError, StorageError
from .filter import DEFAULT_SOLVER, Mode
from .scenarios import RunResult, Scenario
from .simulation import RunSummary, StopRequest, TruthChange, check_output_path, handle_signals, write_json

MODES = [m.value for m in Mode]
COMPARE_ORDER = ["robust", "icl", "oracle"]

Builder = Callable[[argparse.Namespace, str], Scenario]


def build_parser(prog: str, description: str, default_duration: float, default_model: str | None) -> argparse.ArgumentParser:
    parser = Parser(prog=prog, description=description)
    parser.add_argument("--mode", choices=MODES, default="icl", help="how the filter bounds the unknown terms (default: icl)")
    parser.add_argument("--duration", type=float, default=default_duration, metavar="S", help=f"simulated seconds (default: {default_duration:g})")
    if default_model is not None:
        parser.add_argument("--model", default=default_model, metavar="PATH", help=f"MJCF of the same structure (default: {default_model})")
    parser.add_argument("--rrd", metavar="PATH", help="record every physics step to this Rerun file (with --compare: PATH_<mode>.rrd)")
    parser.add_argument("--summary", metavar="PATH", help="write the JSON run summary here")
    parser.add_argument("--compare", action="store_true", help="run robust, icl and oracle on the same scenario, side by side")
    parser.add_argument("--solver", default=DEFAULT_SOLVER, help=f"QP solver: {DEFAULT_SOLVER} (the default, compiled and exact), piqp, or any qpsolvers name")
    parser.add_argument("--solver-warnings", action="store_true", help="show the QP solvers' Python warnings (hidden by default)")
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
    tuning.add_argument(
        "--bound", choices=["transported", "paper"], dest="icl_bound",
        help="how icl bounds a row's unknown term: transported set (default) or the paper's eq. 17",
    )
    tuning.add_argument(
        "--no-self-check", action="store_false", dest="self_check", default=None,
        help="do not check the data against the certificate (demonstration only: a change of the truth then goes unnoticed)",
    )
    truth = parser.add_argument_group("changes of the truth during the run")
    truth.add_argument(
        "--change", action="append", default=[], metavar="T:NAME=VALUE", type=_truth_change,
        help="set true parameter NAME (a theta name, e.g. mass, damping_x) to VALUE at T seconds; repeatable",
    )
    return parser


def _truth_change(text: str) -> TruthChange:
    try:
        return TruthChange.parse(text)
    except IclSafeError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _fmt(x: float | None) -> str:
    if x is None:
        return "n/a"
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def _g5(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.5g}"


def describe(summary: RunSummary) -> str:
    """A few human lines about one run."""
    s = summary
    theta = ", ".join(
        f"{n} {_fmt(a)} -> {_fmt(b)} (true {_fmt(t)})"
        for n, a, b, t in zip(s.theta_names, s.theta_hat_initial, s.theta_hat_final, s.theta_true_final)
    )
    status = "" if s.status == "completed" else f"  ** {s.status.upper()}: {s.stop_reason} **"
    us = "n/a" if s.us_per_step is None else f"{s.us_per_step:.0f}"
    active = "n/a" if s.filter_active_fraction is None else f"{100 * s.filter_active_fraction:.0f}%"
    lines = [
        f"{s.scenario} [{s.mode}]  {s.duration:g} s, {s.steps} steps of {s.physics_dt * 1e3:g} ms, "
        f"{us} us/step ({s.wall_time_s:.1f} s wall){status}",
        f"  safety    max h = {_g5(s.max_barrier)} ({s.barrier_violation_steps} steps with h > 0), "
        f"infeasible steps {s.infeasible_steps}, filter active {active} of steps",
        f"  learning  ||theta_tilde|| {_fmt(s.theta_error_initial)} -> {_fmt(s.theta_error_final)}, "
        f"theta_UB final {_fmt(s.theta_bound_final)}, certificate violated on {s.bound_violation_steps} steps",
        f"  theta     {theta}",
        f"  late peak L = max h over the last third = {_g5(s.late_peak())}",
    ]
    if s.fault_steps or s.first_fault:
        first = s.first_fault or {}
        lines.append(
            f"  faults    {s.fault_steps} steps; first at t={first.get('time', float('nan')):.4g} s: {first.get('cause')}"
        )
    for change in s.truth_changes:
        lines.append(f"  truth     t={change['time']:.4g} s: {change['name']} -> {change['value']:g}")
    for event in s.certificate_resets:
        lines.append(
            f"  self-check t={event['time']:.4g} s: certificate found false (residual {event['residual']:.3g} > "
            f"{event['threshold']:.3g}); estimator restarted, robust bound from the next step"
        )
    if s.recording:
        lines.append(f"  recording {s.recording}  (open with: rerun {s.recording})")
    return "\n".join(lines)


def compare_table(summaries: dict[str, RunSummary]) -> str:
    """The modes side by side, and the two ratios of the paper's effect."""
    modes = [m for m in COMPARE_ORDER if m in summaries]
    rows: list[tuple[str, Callable[[RunSummary], Any]]] = [
        ("status", lambda s: s.status),
        ("max h", lambda s: _g5(s.max_barrier)),
        ("L (max h, last third)", lambda s: _g5(s.late_peak())),
        ("steps with h > 0", lambda s: s.barrier_violation_steps),
        ("infeasible steps", lambda s: s.infeasible_steps),
        ("certificate violations", lambda s: s.bound_violation_steps),
        ("certificate resets", lambda s: len(s.certificate_resets)),
        ("||theta_tilde|| final", lambda s: _fmt(s.theta_error_final)),
        ("theta_UB final", lambda s: _fmt(s.theta_bound_final)),
        ("filter active", lambda s: "n/a" if s.filter_active_fraction is None else f"{100 * s.filter_active_fraction:.0f}%"),
        ("fault steps", lambda s: s.fault_steps),
        ("us / step", lambda s: "n/a" if s.us_per_step is None else f"{s.us_per_step:.0f}"),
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
    """``L_robust / L_icl`` and ``L_icl / L_oracle``; empty unless all three modes completed with a nonzero ``L``."""
    if not all(m in summaries and summaries[m].status == "completed" for m in COMPARE_ORDER):
        return {}
    L = {m: summaries[m].late_peak() for m in COMPARE_ORDER}
    if any(value is None for value in L.values()) or L["icl"] == 0 or L["oracle"] == 0:
        return {}
    return {"robust_over_icl": L["robust"] / L["icl"], "icl_over_oracle": L["icl"] / L["oracle"]}  # type: ignore[operator]


def _rrd_for(base: str | None, mode: str, compare: bool) -> str | None:
    if base is None:
        return None
    if not compare:
        return base
    p = Path(base)
    return str(p.with_name(f"{p.stem}_{mode}{p.suffix or '.rrd'}"))


def check_outputs(summary: str | None, recordings: Sequence[str]) -> None:
    """Check every output before anything runs: each writable, none a directory, all distinct.

    Raises:
        ConfigurationError: One line naming the path.
    """
    seen: dict[str, str] = {}
    for what, path in [("summary", summary), *(("recording", r) for r in recordings)]:
        if path is None:
            continue
        check_output_path(path, what)
        key = os.path.realpath(path)
        if key in seen:
            raise ConfigurationError(
                f"the {what} and the {seen[key]} would both be written to {path!r}; give --rrd and --summary different paths"
            )
        seen[key] = what


@contextlib.contextmanager
def solver_warnings(show: bool) -> Iterator[None]:
    """Hide the QP solvers' Python warnings unless ``show`` (C-level solver output is not affected)."""
    with warnings.catch_warnings():
        if not show:
            if "qpsolvers" in sys.modules:  # (not imported for it: a run with the default solver never loads qpsolvers)
                try:
                    from qpsolvers.warnings import QPWarning

                    warnings.simplefilter("ignore", QPWarning)
                except ImportError:  # pragma: no cover - older qpsolvers
                    pass
            warnings.filterwarnings(
                "ignore", module=r"(qpsolvers|piqp|proxsuite|clarabel|daqp|quadprog|osqp|scs|ecos|cvxopt|highspy)(\..*)?$"
            )
            warnings.filterwarnings("ignore", module=r"iclsafe\.filter(\..*)?$")
        yield


class RecordingFailed(StorageError):
    """The recording could not be written (e.g. the disk is full); its unfinished file was removed."""

    def __init__(self, path: str | None, cause: BaseException) -> None:
        directory = Path(path or ".").parent
        try:
            free = f"; {shutil.disk_usage(directory).free} bytes free there"
        except OSError:
            free = ""
        reason = cause.strerror if isinstance(cause, OSError) and cause.strerror else f"{type(cause).__name__}: {cause}"
        super().__init__(
            f"the recording {path!r} could not be written ({' '.join(str(reason).split())}{free}); its unfinished file "
            "was removed and an earlier recording at that path is untouched"
        )


def _discard_unfinished_recording(path: str | None) -> bool:
    """Remove the unfinished file of a recording that could not be completed; whether there was one."""
    if path is None:
        return False
    from .recording.recorder import partial_path

    unfinished = partial_path(path)
    try:
        unfinished.unlink()
    except FileNotFoundError:
        return False
    except OSError:
        pass
    return True


def _exit_status(stop: StopRequest) -> int:
    """130 for SIGINT (or a KeyboardInterrupt), 143 for SIGTERM: 128 + the signal number."""
    return 128 + (stop.signal if stop.signal is not None else int(signal.SIGINT))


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
    keep_trace: Callable[[argparse.Namespace], bool] | bool = False,
) -> int:
    """Parse flags, run the scenario (or all modes with ``--compare``), report. Returns the exit status.

    Args:
        keep_trace: Whether the runs keep their whole trace in memory (``after_run`` needs
            it, e.g. for figures), or a function of the parsed flags that says so. The
            default streams it: memory does not grow with ``--duration``.
    """
    parser = build_parser(prog, description, default_duration, default_model)
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    stop = StopRequest()
    with handle_signals(stop), solver_warnings(args.solver_warnings):
        startup.started()
        signum = startup.take()  # a signal while the command was starting (imports): stop before the first step
        if signum is not None:
            stop.request(startup.name(signum), signum)
        return _run(args, prog, build, after_run, keep_trace(args) if callable(keep_trace) else bool(keep_trace), stop)


class _SummaryKeeper:
    """The summaries of the modes run so far: each printed as it comes, and the JSON (``--summary``) rewritten
    with it (with ``--compare``: every mode kept so far, and the ratios)."""

    def __init__(self, path: str | None, compare: bool) -> None:
        self.path, self.compare = path, compare
        self.summaries: dict[str, RunSummary] = {}

    def keep(self, summary: RunSummary) -> None:
        """Print one mode's summary and write the JSON so far (only finished modes with --compare)."""
        self.summaries[summary.mode] = summary
        print(describe(summary), flush=True)
        if self.path:
            payload: Any = summary.to_dict() if not self.compare else {
                **{m: s.to_dict() for m, s in self.summaries.items()},
                "ratios": compare_ratios(self.summaries),
            }
            write_json(payload, self.path)


def _run(
    args: argparse.Namespace,
    prog: str,
    build: Builder,
    after_run: Callable[[argparse.Namespace, dict[str, RunResult]], None] | None,
    keep_trace: bool,
    stop: StopRequest,
) -> int:
    """Check the outputs, run each mode in turn (until one does not complete or a stop is asked for), report.

    Returns the exit status: 0, 2 after an error (one line on stderr), 130 or 143 when interrupted.
    """
    modes = COMPARE_ORDER if args.compare else [args.mode]
    recordings = {m: _rrd_for(args.rrd, m, args.compare) for m in modes}
    results: dict[str, RunResult] = {}
    keeper = _SummaryKeeper(args.summary, args.compare)
    try:
        check_outputs(args.summary, [r for r in recordings.values() if r is not None])
        for mode in modes:
            if stop.reason is not None:
                break
            result = _run_mode(build(args, mode), args, recordings[mode], keep_trace, stop, keeper)
            results[mode] = result
            keeper.keep(result.summary)
            if result.summary.status != "completed":
                break
        if stop.reason is not None:
            print(_interrupted_line(prog, stop, keeper.summaries, args.summary), file=sys.stderr)
            return _exit_status(stop)
        _report(args, keeper.summaries, results, after_run)
    except IclSafeError as err:
        written = args.summary and (getattr(err, "result", None) or keeper.summaries)
        note = f" (summary of the run so far written to {args.summary})" if written else ""
        print(f"{prog}: error: {' '.join(str(err).split())}{note}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{prog}: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (the summary and recordings written so far are kept)", file=sys.stderr)
        return 130
    return 0


def _run_mode(
    scenario: Scenario, args: argparse.Namespace, recording: str | None, keep_trace: bool, stop: StopRequest,
    keeper: _SummaryKeeper,
) -> RunResult:
    """Run one mode; if anything stops it, keep the summary of the run so far and remove an unfinished recording.

    Raises:
        RecordingFailed: The run failed (not with an iclsafe error or a Ctrl-C) and left an unfinished recording.
    """
    try:
        return scenario.run(args.duration, rrd=recording, keep_trace=keep_trace, stop=stop, changes=args.change)
    except BaseException as err:  # keep the run so far, whatever stopped it (a bug still shows its traceback)
        partial = getattr(err, "result", None)
        lost = _discard_unfinished_recording(recording)
        if partial is not None:
            keeper.keep(partial.summary)
        if lost and not isinstance(err, IclSafeError | KeyboardInterrupt):
            raise RecordingFailed(recording, err) from None
        raise


def _interrupted_line(prog: str, stop: StopRequest, summaries: dict[str, RunSummary], summary_path: str | None) -> str:
    """What a stopped run says on stderr: the signal, where the last mode run stopped, what was written."""
    where = summaries[max(summaries, key=lambda m: COMPARE_ORDER.index(m))] if summaries else None
    at = f" at t={where.duration:g} s (step {where.steps})" if where is not None and where.status != "completed" else ""
    written = f"; summary written to {summary_path}" if summary_path and summaries else ""
    return f"{prog}: interrupted by {stop.reason}{at}{written}; recordings written so far are kept"


def _report(
    args: argparse.Namespace, summaries: dict[str, RunSummary], results: dict[str, RunResult],
    after_run: Callable[[argparse.Namespace, dict[str, RunResult]], None] | None,
) -> None:
    """After every mode ran: the side-by-side table (``--compare``), where the summary went, then ``after_run``."""
    if args.compare:
        print()
        print(compare_table(summaries))
    if args.summary:
        print(f"summary written to {args.summary}")
    if after_run is not None:
        after_run(args, results)
