"""The ``iclsafe`` command: ``campaign``, ``replay``, ``run`` and ``check``.

    iclsafe run point_mass --compare                  # a ready-made scenario, as demos/point_mass.py
    iclsafe check panda                               # can the robust filter keep its first second?
    iclsafe check mypkg.scenarios:randomizer          # the same for episode 0 of a campaign scenario of your own
    iclsafe campaign point_mass --episodes 500 --seed 1 --duration 30 --results out/pm.parquet
    iclsafe campaign point_mass --episodes 500 --seed 1 --duration 30 --results out/pm.parquet --resume
    iclsafe replay out/pm.parquet --episode 17 --mode icl --rrd out/pm_17.rrd

Bad input (an unknown scenario or mode, ``--episodes`` <= 0 or too many to keep track of, a
``--duration`` whose run cannot fit, a results path that cannot be written or that another
campaign is writing, outputs that clash with each other or with an input, a results file of
another campaign on ``--resume``) gives a one-line error on stderr and exit status 2, before
anything is written. SIGINT/SIGTERM stop a campaign: every finished row is written and the file
consolidated, the report and ``--summary`` are written, exit 130/143; ``--resume`` continues it.
A full disk or a lost folder is one line and exit 2, with every row already on disk kept and only files
that exist named. A flag given twice is refused in one line (``--change`` and ``--payload-change`` repeat by
design). ``replay`` imports the ``module:factory`` of a results file only when ``--scenario`` names the
same one, and runs the campaign's checks first; the scenario check of ``campaign`` and ``replay`` ends after
``--check-timeout`` seconds. A signal while the command starts (imports, set-up) ends it with one line and 130/143.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import startup  # nothing heavy is imported before main() has installed its start-up signal handling
from .arguments import Parser
from .exceptions import ConfigurationError, IclSafeError
from .ready_made import NAMES

PROG = "iclsafe"
MODES = ("icl", "robust", "oracle")  # = campaign.settings.MODES (checked by a test)
DEFAULT_SOLVER = "projection"  # = filter.DEFAULT_SOLVER (checked by the same test)
CHECK_TIMEOUT = 600.0  # = campaign.preflight.CHECK_TIMEOUT (checked by the same test)


def build_parser() -> argparse.ArgumentParser:
    """The command line (building it loads nothing heavy: the ready-made names are :data:`iclsafe.ready_made.NAMES`)."""
    parser = Parser(prog=PROG, description="Adaptive safety with ICL: ready-made runs, safety campaigns, replays.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    run = sub.add_parser("run", help="run a ready-made scenario or episode N of a module:factory (the demos' flags: iclsafe run NAME --help)")
    check = sub.add_parser("check", help="whether the robust filter keeps a ready-made scenario's first second, and what would fix it")
    run.add_argument("scenario", choices=sorted(NAMES))
    check.add_argument("scenario", choices=sorted(NAMES))

    camp = sub.add_parser("campaign", help="run many randomized episodes and write one row per (episode, mode) to Parquet")
    camp.add_argument("scenario", help=f"{', '.join(NAMES)}, or module:factory")
    camp.add_argument("--episodes", type=int, required=True, metavar="N", help="episodes (> 0); episode i draws from SeedSequence(S).spawn(N)[i]")
    camp.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    camp.add_argument("--modes", nargs="+", default=["icl", "robust", "oracle"], metavar="MODE", help="filter modes (default: icl robust oracle)")
    camp.add_argument("--duration", type=float, default=30.0, metavar="T", help="simulated seconds per run (default 30)")
    camp.add_argument("--results", required=True, metavar="FILE.parquet", help="results file (appended to as runs finish; one campaign at a time)")
    camp.add_argument("--workers", type=int, metavar="K", help="parallel workers (default: every core; more than the cores is capped)")
    camp.add_argument("--engine", choices=["local", "ray"], default="local", help="local process pool (default) or Ray")
    camp.add_argument("--address", metavar="ADDR", help="with --engine ray: join this cluster (default: start a local Ray)")
    camp.add_argument("--resume", action="store_true", help="continue the campaign in --results: skip the (episode, mode) pairs it has "
                      "(error rows are run again); a missing file starts the campaign")
    camp.add_argument("--no-retry-errors", action="store_true", help="with --resume: keep the error rows instead of running them again")
    camp.add_argument("--summary", metavar="FILE.json", help="write the per-mode table, the runs to look at and the failures as JSON")
    camp.add_argument("--plots", metavar="DIR", help="write histograms (L per mode, L_robust/L_icl) as PNGs (needs matplotlib)")
    camp.add_argument("--randomize-gain", action="store_true", help="also draw the ICL gain (a factor in [0.5, 2], log-uniform)")
    camp.add_argument("--solver", default=DEFAULT_SOLVER, help=f"QP solver (default {DEFAULT_SOLVER})")
    camp.add_argument("--no-progress", action="store_true", help="no progress bar")
    camp.add_argument("--check-timeout", type=float, default=CHECK_TIMEOUT, metavar="SECONDS",
                      help=f"end the scenario check (importing the scenario, drawing and building episode 0) after this long "
                      f"(default {CHECK_TIMEOUT:g}; a factory that never returns is then one line)")

    rep = sub.add_parser("replay", help="re-run one (episode, mode) of a results file and compare it with its row")
    rep.add_argument("results", metavar="FILE.parquet")
    rep.add_argument("--episode", type=int, required=True, metavar="I")
    rep.add_argument("--mode", required=True, metavar="M")
    rep.add_argument("--rrd", metavar="PATH", help="record every physics step of the replay to this Rerun file")
    rep.add_argument("--scenario", metavar="MODULE:FACTORY",
                     help="the module:factory the results file was made with: replay imports and calls it only when it is "
                     "given here, equal to the file's (a built-in scenario needs no flag); a file cannot choose the code you run")
    rep.add_argument("--check-timeout", type=float, default=CHECK_TIMEOUT, metavar="SECONDS",
                     help=f"end the scenario check before the replay after this long (default {CHECK_TIMEOUT:g})")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``iclsafe``; returns the exit status."""
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    startup.install(PROG)
    # Rerun's native writer logs its own lines when a recording fails (a full disk); the command
    # reports that failure itself, in one line.
    os.environ.setdefault("RUST_LOG", "off")
    try:
        status = _main(list(sys.argv[1:] if argv is None else argv))
        late = startup.take()
        if late is not None and status == 0:
            print(f"{PROG}: interrupted by {startup.name(late)} at the end; everything was written", file=sys.stderr)
            status = 128 + late
        return status
    finally:
        startup.started()
        startup.take()
        for s, handler in previous.items():
            if handler is not None:
                signal.signal(s, handler)


def _named_scenario(args_list: list[str]) -> int | None:
    """``run`` or ``check`` of a ready-made scenario, or ``check`` of a ``module:factory``: its exit status; else ``None``."""
    if args_list[:1] not in (["run"], ["check"]) or len(args_list) < 2 or args_list[1].startswith("-"):
        return None
    from .ready_made import check_ready_made, run_ready_made

    name, rest = args_list[1], args_list[2:]
    if name in NAMES:
        return run_ready_made(name, rest) if args_list[0] == "run" else check_ready_made(name, rest)
    if ":" in name:
        return _run_factory(name, rest) if args_list[0] == "run" else _check_factory(name, rest)
    return None


def _main(args_list: list[str]) -> int:
    status = _named_scenario(args_list)
    if status is not None:
        return status
    parser = build_parser()
    args = parser.parse_args(args_list)
    try:
        if args.command == "campaign":
            return _campaign(args)
        if args.command == "replay":
            return _replay(args)
        parser.error("run needs a scenario name")  # (reached only for "run" without a known name)
    except IclSafeError as err:
        print(f"{PROG} {args.command}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{PROG} {args.command}: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


def _episode_arguments(parser: argparse.ArgumentParser) -> None:
    """``--episode`` and ``--seed`` of a ``module:factory`` scenario (the episode drawn as ``iclsafe campaign`` draws it)."""
    parser.add_argument("--episode", type=int, default=0, metavar="N", help="the episode to run (default 0)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="the campaign's seed (default 0)")
    parser.add_argument("--randomize-gain", action="store_true", help="the campaign drew the ICL gain too (campaign --randomize-gain)")


def _factory_episode(scenario: str, args: argparse.Namespace) -> tuple[Any, Any]:
    """``(randomizer, episode spec)``: episode ``--episode`` of the campaign scenario ``scenario`` (``module:factory``) drawn
    from ``--seed`` as ``iclsafe campaign`` draws it (``SeedSequence(S).spawn(N)[i]`` is ``SeedSequence(S, spawn_key=(i,))``)."""
    import numpy as np

    from .campaign.registry import resolve

    episode, seed = args.episode, args.seed
    if episode < 0 or seed < 0:
        raise ConfigurationError(f"--episode and --seed must be >= 0, got {episode} and {seed}")
    randomizer = resolve(scenario)
    return randomizer, randomizer.draw(episode, np.random.SeedSequence(seed, spawn_key=(episode,)), args.randomize_gain)


def _run_factory(scenario: str, argv: list[str]) -> int:
    """``iclsafe run module:factory``: episode ``--episode`` of a campaign's own scenario (``factory()`` returns an
    :class:`~iclsafe.campaign.ScenarioRandomizer`), run with the demos' flags (mode, duration, recording, summary,
    ``--compare``, solver, ``--change``). The ready-made scenarios' tuning flags (``--icl-gain``, ``--initial-q``, ...)
    are refused: such a scenario's settings are its factory's."""
    from .cli import run_demo
    from .scenarios.entry import config_overrides

    drawn: list[tuple[Any, Any]] = []

    def build(args: argparse.Namespace, mode: str) -> Any:
        given = config_overrides(args)
        if given:
            flags = ", ".join("--" + name.replace("_", "-") for name in given)
            raise ConfigurationError(f"{flags}: a module:factory scenario takes its settings from its factory, not from these flags")
        if not drawn:  # (once: --compare builds every mode from the same episode)
            drawn.append(_factory_episode(scenario, args))
        randomizer, spec = drawn[0]
        return randomizer.build(spec, mode, solver=args.solver)

    return run_demo(
        argv, prog=f"{PROG} run {scenario}", build=build, default_duration=30.0, add_arguments=_episode_arguments,
        description="Run episode N of a campaign scenario of your own (module:factory), drawn as iclsafe campaign draws it.",
    )


def _check_factory(scenario: str, argv: list[str]) -> int:
    """``iclsafe check module:factory``: the robust start check of episode ``--episode`` of a campaign's own scenario
    (``factory()`` returns an :class:`~iclsafe.campaign.ScenarioRandomizer`, as ``iclsafe campaign`` takes it; the
    episode drawn as the campaign draws it from ``--seed``). Exit 0 when feasible, 1 when not, 2 on bad input."""
    from .scenarios.check import CHECK_DURATION

    prog = f"{PROG} check {scenario}"
    parser = Parser(prog=prog, description="Robust start check of episode N of a campaign scenario of your own (module:factory).")
    _episode_arguments(parser)
    parser.add_argument("--duration", type=float, default=CHECK_DURATION, metavar="S", help=f"seconds checked (default {CHECK_DURATION:g})")
    args = parser.parse_args(argv)
    try:
        randomizer, spec = _factory_episode(scenario, args)
        report = randomizer.build(spec, "robust").check(args.duration)
    except IclSafeError as err:
        print(f"{prog}: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(report.describe())
    return 0 if report.feasible else 1


def _check_timeout(seconds: float) -> None:
    import math

    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigurationError(f"--check-timeout must be a positive, finite number of seconds, got {seconds!r}")


def _interrupted_at_start(command: str, signum: int) -> int:
    print(f"{PROG} {command}: interrupted by {startup.name(signum)} while starting; nothing was written", file=sys.stderr)
    return 128 + signum


# ---------------------------------------------------------------------------------- outputs
def _is_parquet(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            return f.read(4) == b"PAR1"
    except OSError:
        return False


def _inside(path: Path, directory: Path) -> bool:
    return path == directory or directory in path.parents


def check_outputs(outputs: list[tuple[str, str, Path, bool]], inputs: list[tuple[str, str, Path]]) -> None:
    """Every output against every other and against the inputs (real paths: symlinks resolved), before anything is written.

    Args:
        outputs: ``(what, as given, real path, is_directory)``; a directory clashes with anything inside it.
        inputs: ``(what, as given, real path)``.

    Raises:
        ConfigurationError: One line naming the two that clash (or an output that holds Parquet data).
    """
    for k, (what, given, real, is_dir) in enumerate(outputs):
        for what2, given2, real2, is_dir2 in outputs[:k]:
            if real == real2 or (is_dir2 and _inside(real, real2)) or (is_dir and _inside(real2, real)):
                raise ConfigurationError(
                    f"the {what} {given!r} and the {what2} {given2!r} are the same path ({str(real)!r}) or one holds the other; "
                    "give them different paths"
                )
        for what2, given2, real2 in inputs:
            if real == real2 or (is_dir and _inside(real2, real)):
                raise ConfigurationError(f"the {what} {given!r} would overwrite the {what2} {given2!r}; give another path")
        if not is_dir and real.is_file() and _is_parquet(real) and what != "results":
            raise ConfigurationError(
                f"the {what} {given!r} is an existing Parquet file (results of a campaign?); it is not overwritten: give another path"
            )


def _campaign_outputs(args: argparse.Namespace) -> tuple[dict[str, Path], list[tuple[str, str, Path, bool]]]:
    from .campaign.report import plot_files
    from .campaign.store import output_paths, real_path

    paths = output_paths(args.results)
    outputs: list[tuple[str, str, Path, bool]] = [
        ("results", args.results, paths["results"], False),
        ("results' parts folder", str(paths["parts"]), paths["parts"], True),
        ("results' lock file", str(paths["lock"]), paths["lock"], False),
    ]
    if args.summary:
        paths["summary"] = real_path(args.summary)
        outputs.append(("summary", args.summary, paths["summary"], False))
    if args.plots:
        paths["plots"] = real_path(args.plots)
        outputs.append(("plots folder", args.plots, paths["plots"], False))
        outputs.extend(("plot", str(f), real_path(f), False) for f in plot_files(args.plots))
    return paths, outputs


def _scenario_inputs(scenario: str) -> list[tuple[str, str, Path]]:
    """The file of a ``module:factory`` scenario's module (an input no output may overwrite)."""
    import importlib.util

    module, sep, _ = scenario.partition(":")
    if not sep:
        return []
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return []
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        return []
    return [("scenario module", spec.origin, Path(os.path.realpath(spec.origin)))]


def _check_directory(path: str, what: str) -> None:
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigurationError(f"the {what} directory {path!r} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise ConfigurationError(f"cannot create the {what} directory {path!r} ({err.strerror or err})") from None


# ---------------------------------------------------------------------------------- campaign
def _campaign(args: argparse.Namespace) -> int:
    """``iclsafe campaign``: check everything, then run the pending units, then report.

    The driver stays light (bookkeeping and Parquet): nothing here loads the simulation stack; the
    checks that need the scenario run in a process of their own (campaign/preflight.py).
    """
    from .campaign.preflight import check_scenario

    # Everything is checked before anything is written.
    _check_timeout(args.check_timeout)
    settings, paths, store, stale = _campaign_store(args)
    engine = _campaign_engine(args)
    should_stop = lambda: startup.pending() is not None  # noqa: E731
    engine.prepare(settings)  # the local workers load the stack while the check runs
    try:
        if check_scenario(settings, engine.workers if args.address is None else 1, should_stop, timeout=args.check_timeout) is None:
            return _interrupted_at_start("campaign", startup.take() or int(signal.SIGINT))
        if args.plots:
            _check_directory(args.plots, "plots")
        for note in getattr(engine, "notes", []):
            print(f"{PROG} campaign: note: {note}", file=sys.stderr)
        signum = startup.take()
        if signum is not None:
            return _interrupted_at_start("campaign", signum)
        ran = _campaign_run(args, settings, store, engine, stale)
    finally:
        engine.close()  # (a refused check or a signal: the workers started early end here)
    if isinstance(ran, int):
        return ran
    return _campaign_report(args, settings, paths, engine, *ran)


def _campaign_store(args: argparse.Namespace) -> tuple[Any, dict[str, Path], Any, Any]:
    """The settings, the output paths (checked against each other and the inputs) and the results store.

    The store's lock is taken and released at once (a campaign running on the same results refuses
    here, before anything is built); the stale lock it took over, if any, is returned to be named.
    """
    from .campaign.settings import CampaignSettings
    from .campaign.store import ResultStore
    from .files import check_output_path

    settings = CampaignSettings(
        scenario=args.scenario, episodes=args.episodes, seed=args.seed, modes=tuple(args.modes), duration=args.duration,
        randomize_gain=args.randomize_gain, solver=args.solver,
    )
    if args.no_retry_errors and not args.resume:
        raise ConfigurationError("--no-retry-errors is for --resume (it keeps the error rows of the file instead of running them again)")
    paths, outputs = _campaign_outputs(args)
    check_outputs(outputs, _scenario_inputs(settings.scenario))
    check_output_path(paths["results"], "results")
    store = ResultStore(args.results, settings)
    store.lock.acquire()
    stale = store.lock.stale
    store.lock.release()
    if args.summary:
        check_output_path(paths["summary"], "summary")
    if args.plots:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise ConfigurationError("--plots needs matplotlib: pip install 'iclsafe[plots]'")
    return settings, paths, store, stale


def _campaign_engine(args: argparse.Namespace) -> Any:
    """The engine ``--engine`` names (not started yet)."""
    if args.engine == "ray":
        from .campaign.ray_engine import RayEngine

        return RayEngine(workers=args.workers, address=args.address)
    from .campaign.local_engine import LocalEngine

    if args.address is not None:
        raise ConfigurationError("--address is for --engine ray")
    return LocalEngine(workers=args.workers)


def _campaign_run(args: argparse.Namespace, settings: Any, store: Any, engine: Any, stale: Any) -> int | tuple[Any, Any]:
    """Start the engine, open the store (``--resume``: its pending units) and run them.

    Returns ``(outcome, table of every row)``, or the exit status when a signal came first.
    """
    from .campaign.lock import describe_owner
    from .campaign.row import arrow_schema
    from .campaign.runner import CampaignStop, run_campaign, stop_on_signals
    from .campaign.store import read_table

    stop = CampaignStop()
    try:
        engine.start()
        signum = startup.take()
        if signum is not None:
            return _interrupted_at_start("campaign", signum)
        states = store.open(args.resume)
        if stale:
            print(f"{PROG} campaign: note: took over the stale lock of {describe_owner(stale)} (no longer running)", file=sys.stderr)
        units = states.pending(retry_errors=not args.no_retry_errors)
        if args.resume and not states.count(1) and not states.count(2):
            print(f"{PROG} campaign: note: {args.results} has no rows yet; starting the campaign", file=sys.stderr)
        retried = states.count(2) if not args.no_retry_errors else 0
        if retried:
            print(f"{PROG} campaign: note: running the {retried} error row(s) of {args.results} again "
                  "(--no-retry-errors keeps them)", file=sys.stderr)
        del states
        startup.started()
        with stop_on_signals(stop):
            signum = startup.take()
            if signum is not None:
                stop.request(startup.name(signum), signum)
            try:
                outcome = run_campaign(settings, store, engine, units=units, stop=stop, progress=False if args.no_progress else None)
            except KeyboardInterrupt:
                print(f"{PROG} campaign: interrupted; the rows finished so far are in {args.results} (--resume continues)", file=sys.stderr)
                return 130
        table = read_table(store.path)[1] if outcome.rows else arrow_schema().empty_table()
    finally:
        store.close()
        engine.close()
    return outcome, table


def _campaign_report(args: argparse.Namespace, settings: Any, paths: dict[str, Path], engine: Any, outcome: Any, table: Any) -> int:
    """Print the report, write the summary and plots asked for; the exit status (128 + signal if interrupted)."""
    from .campaign.report import summarize, write_plots
    from .files import write_json

    report = summarize(settings, table)
    print(f"{settings.scenario}: {outcome.ran} runs in {outcome.wall_time_s:.1f} s with {engine.name} x{engine.workers}"
          + (f" ({outcome.skipped} already in the file)" if outcome.skipped else "") + f"; results in {args.results}")
    print(report.table())
    if args.summary:
        payload: dict[str, Any] = {
            **report.to_dict(), "wall_time_s": outcome.wall_time_s, "engine": engine.name, "workers": engine.workers,
            "interrupted": outcome.interrupted,
        }
        write_json(payload, paths["summary"])
        print(f"summary written to {args.summary}")
    if args.plots:
        for path in write_plots(settings, table, paths["plots"]):
            print(f"plot written to {path}")
    if outcome.interrupted is not None:
        print(f"{PROG} campaign: interrupted by {outcome.interrupted}; {outcome.rows} of {outcome.total} rows are in "
              f"{args.results}; --resume continues", file=sys.stderr)
        return 128 + int(getattr(signal, outcome.interrupted, signal.SIGINT))
    return 0


# ---------------------------------------------------------------------------------- replay
def _replay(args: argparse.Namespace) -> int:
    """``iclsafe replay``: run one row's unit again and compare (an error row: run it on a fresh worker).

    The file's scenario is imported only when it is built in or the command line names it (``--scenario``); the
    campaign's checks run first (the size rules, the recording's disk, ``--check-timeout``); a recording that
    could not be written is one line (exit 2), with its unfinished file removed.
    """
    from .campaign.preflight import check_scenario
    from .campaign.store import read_row

    _check_timeout(args.check_timeout)
    settings, row = read_row(args.results, args.episode, args.mode)
    _check_replay_scenario(args, settings.scenario)  # before anything of the file's scenario is imported
    if args.mode not in MODES or args.mode not in settings.modes:
        raise ConfigurationError(f"mode {args.mode!r} is not one of this campaign's modes: {' '.join(settings.modes)}")
    if row is None:
        raise ConfigurationError(
            f"{args.results!r} has no row for episode {args.episode} in mode {args.mode} (episodes 0..{settings.episodes - 1}; "
            "a campaign that was stopped may not have run it yet)"
        )
    _check_row_seed(settings, row)
    rrd = _replay_recording(args)
    # the campaign's own checks (the size rules, the recording's disk), in a process of their own, with a time limit
    should_stop = lambda: startup.pending() is not None  # noqa: E731
    rrd_text = None if rrd is None else str(rrd)
    if check_scenario(settings, 1, should_stop, timeout=args.check_timeout, rrd=rrd_text, bookkeeping=False) is None:
        return _interrupted_at_start("replay", startup.take() or int(signal.SIGINT))
    signum = startup.take()
    if signum is not None:
        return _interrupted_at_start("replay", signum)
    title = f"episode {row.episode} [{row.mode}] of {settings.scenario} (seed {row.seed_entropy}, spawn key {list(row.seed_spawn_key)})"
    before = _file_identity(rrd)
    if row.status == "error":
        again = _replay_error_row_run(settings, row, rrd)
    else:
        from .campaign.worker import run_unit

        again = run_unit(settings, row.episode, row.mode, rrd=rrd)
    if rrd is not None:
        _check_recording_written(args.rrd, rrd, before, again)
    if row.status == "error":
        return _replay_error_row(args, row, rrd, title, again)
    return _replay_compare(args, row, rrd, title, again)


def _check_replay_scenario(args: argparse.Namespace, scenario: str) -> None:
    """A ``module:factory`` recorded in the file is code: it runs only when the command line names the same one."""
    import shlex

    given = args.scenario
    if given is None and scenario in NAMES:
        return
    if given is None:
        raise ConfigurationError(
            f"{args.results!r} was made with the scenario {scenario!r}, a module:factory that replay would import and call; "
            f"replay runs it only if you name it: --scenario {shlex.quote(scenario)} (only for code you trust)"
        )
    if given != scenario:
        raise ConfigurationError(
            f"--scenario {given!r} is not the scenario of {args.results!r}, which was made with {scenario!r}; "
            f"give --scenario {shlex.quote(scenario)} to replay it (it imports and calls that code), or another file"
        )


def _file_identity(path: Path | None) -> tuple[int, int, int] | None:
    """What tells a new file at ``path`` from the one there now (``None``: no file)."""
    if path is None:
        return None
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns


def _check_recording_written(given: str, rrd: Path, before: tuple[int, int, int] | None, again: Any) -> None:
    """The replay's recording is a new complete file at ``rrd``; else its unfinished file is removed and one line says so.

    Raises:
        StorageError: The recording was not written (a full disk, a folder that vanished, ...).
    """
    import shutil

    from .exceptions import StorageError
    from .files import partial_path

    now = _file_identity(rrd)
    if now is not None and now != before:
        return
    try:
        partial_path(rrd).unlink()
    except OSError:
        pass
    cause = " ".join(str(again.error).split()) if again.status == "error" and again.error else "the run ended before the recording was complete"
    try:
        free = f"; {shutil.disk_usage(rrd.parent).free} bytes free in {str(rrd.parent)!r}"
    except OSError:
        free = f"; its folder {str(rrd.parent)!r} is gone" if not rrd.parent.exists() else ""
    kept = "the recording there before is untouched" if before is not None else "no file is left there"
    raise StorageError(
        f"the recording {given!r} could not be written ({cause}{free}); its unfinished file was removed and {kept}; "
        "the replay's numbers are not shown (the run stopped with its recording): free some space or give another --rrd"
    )


def _check_row_seed(settings: Any, row: Any) -> None:
    """The row's seed must be its episode's seed in this campaign (else the file was edited or mixed)."""
    import numpy as np

    seed = np.random.SeedSequence(row.seed_entropy, spawn_key=tuple(row.seed_spawn_key))
    if tuple(seed.spawn_key) != tuple(settings.episode_seed(row.episode).spawn_key) or seed.entropy != settings.seed:
        raise ConfigurationError(f"the row's seed {row.seed_entropy} {list(row.seed_spawn_key)} is not episode {row.episode}'s of this campaign")


def _replay_recording(args: argparse.Namespace) -> Path | None:
    """The ``--rrd`` path, checked against the results file, its parts folder and its lock (``None`` without it)."""
    from .campaign.store import output_paths, real_path
    from .files import check_output_path

    if not args.rrd:
        return None
    paths = output_paths(args.results)
    rrd = real_path(args.rrd)
    check_outputs(
        [("recording", args.rrd, rrd, False)],
        [("results file", args.results, paths["results"]), ("results' parts folder", str(paths["parts"]), paths["parts"]),
         ("results' lock file", str(paths["lock"]), paths["lock"])],
    )
    if _inside(rrd, paths["parts"]):
        raise ConfigurationError(f"the recording {args.rrd!r} is inside the results' parts folder {str(paths['parts'])!r}; give another path")
    check_output_path(rrd, "recording")
    return rrd


def _replay_error_row_run(settings: Any, row: Any, rrd: Path | None) -> Any:
    """An error row's unit, run again on a fresh worker (it may crash: the driver is never at risk)."""
    from .campaign.local_engine import LocalEngine

    return LocalEngine(workers=1, max_retries=0).run_one(settings, (row.episode, row.mode), rrd=rrd)


def _replay_error_row(args: argparse.Namespace, row: Any, rrd: Path | None, title: str, again: Any) -> int:
    """An error row has no numbers to compare: its unit ran on a fresh worker; 0 if it failed again, 1 if it ran."""
    from .campaign.row import ARROW_TYPES

    print(f"replay of {title}: the row is an error row, with no numbers to compare: {row.error}")
    print("running it again on a fresh worker process:")
    b = again.to_dict()
    for name in ARROW_TYPES:
        print(f"  {name:24s} {_short(b[name]):>28s}")
    if rrd is not None and again.status != "error":
        print(f"recording written to {args.rrd}")
    if again.status == "error":
        print(f"reproduced: the unit fails again: {again.error}")
        return 0
    print(f"{PROG} replay: the error did not reproduce: the unit ran ({again.status}) on a fresh worker; "
          "`iclsafe campaign ... --resume` runs error rows again", file=sys.stderr)
    return 1


def _replay_compare(args: argparse.Namespace, row: Any, rrd: Path | None, title: str, again: Any) -> int:
    """The row's unit, run again here, and the row side by side; 0 if every reproduced column is equal, else 1."""
    from .campaign.row import ARROW_TYPES, NOT_REPRODUCED

    differ = row.mismatches(again)
    a, b = row.to_dict(), again.to_dict()
    print(f"replay of {title}")
    for name in ARROW_TYPES:
        mark = "" if name in NOT_REPRODUCED else ("  ** differs **" if name in differ else "")
        print(f"  {name:24s} {_short(a[name]):>28s}  {_short(b[name]):>28s}{mark}")
    if rrd is not None:
        print(f"recording written to {args.rrd}")
    if differ:
        print(f"{PROG} replay: the replay differs from the row in {', '.join(differ)}", file=sys.stderr)
        return 1
    print("reproduced: every column except wall_time_s is equal")
    return 0


def _short(value: object) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in value) + "]"
    text = str(value)
    return text if len(text) <= 28 else text[:25] + "..."


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
