"""The ``iclsafe`` command: ``campaign``, ``replay``, ``run`` and ``check``.

    iclsafe run point_mass --compare                  # a ready-made scenario, as demos/point_mass.py
    iclsafe check panda                               # can the robust filter keep its first second?
    iclsafe campaign point_mass --episodes 500 --seed 1 --duration 30 --results out/pm.parquet
    iclsafe campaign point_mass --episodes 500 --seed 1 --duration 30 --results out/pm.parquet --resume
    iclsafe replay out/pm.parquet --episode 17 --mode icl --rrd out/pm_17.rrd

Bad input (an unknown scenario or mode, ``--episodes`` <= 0, a results path that cannot be
written, a results file of another campaign on ``--resume``) gives a one-line error on stderr and
exit status 2, before anything is written. SIGINT/SIGTERM stop a campaign: every finished row is
written and the file consolidated, exit 130/143; ``--resume`` continues it.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from typing import NoReturn

from .exceptions import ConfigurationError, IclSafeError
from .filter import Mode

PROG = "iclsafe"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``PROG: error: ...``, exit 2) instead of the usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    from .ready_made import READY_MADE

    parser = _Parser(prog=PROG, description="Adaptive safety with ICL: ready-made runs, safety campaigns, replays.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run a ready-made scenario (the demos' flags: iclsafe run NAME --help)")
    run.add_argument("scenario", choices=sorted(READY_MADE))
    check = sub.add_parser("check", help="whether the robust filter keeps a ready-made scenario's first second, and what would fix it")
    check.add_argument("scenario", choices=sorted(READY_MADE))

    camp = sub.add_parser("campaign", help="run many randomized episodes and write one row per (episode, mode) to Parquet")
    camp.add_argument("scenario", help="point_mass, two_link_arm, paper_example, light_arm, panda, or module:factory")
    camp.add_argument("--episodes", type=int, required=True, metavar="N", help="episodes (> 0); episode i draws from SeedSequence(S).spawn(N)[i]")
    camp.add_argument("--seed", type=int, default=0, metavar="S", help="root seed (default 0)")
    camp.add_argument("--modes", nargs="+", default=["icl", "robust", "oracle"], metavar="MODE", help="filter modes (default: icl robust oracle)")
    camp.add_argument("--duration", type=float, default=30.0, metavar="T", help="simulated seconds per run (default 30)")
    camp.add_argument("--results", required=True, metavar="FILE.parquet", help="results file (appended to as runs finish)")
    camp.add_argument("--workers", type=int, metavar="K", help="parallel workers (default: every core)")
    camp.add_argument("--engine", choices=["local", "ray"], default="local", help="local process pool (default) or Ray")
    camp.add_argument("--address", metavar="ADDR", help="with --engine ray: join this cluster (default: start a local Ray)")
    camp.add_argument("--resume", action="store_true", help="continue the campaign in --results: skip the (episode, mode) pairs it has")
    camp.add_argument("--summary", metavar="FILE.json", help="write the per-mode table and the failures as JSON")
    camp.add_argument("--plots", metavar="DIR", help="write histograms (L per mode, L_robust/L_icl) as PNGs (needs matplotlib)")
    camp.add_argument("--randomize-gain", action="store_true", help="also draw the ICL gain (a factor in [0.5, 2], log-uniform)")
    camp.add_argument("--solver", default="piqp", help="QP solver (default piqp)")
    camp.add_argument("--no-progress", action="store_true", help="no progress bar")

    rep = sub.add_parser("replay", help="re-run one (episode, mode) of a results file and compare it with its row")
    rep.add_argument("results", metavar="FILE.parquet")
    rep.add_argument("--episode", type=int, required=True, metavar="I")
    rep.add_argument("--mode", required=True, metavar="M")
    rep.add_argument("--rrd", metavar="PATH", help="record every physics step of the replay to this Rerun file")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``iclsafe``; returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list[:1] == ["run"] and len(args_list) >= 2 and not args_list[1].startswith("-"):
        from .ready_made import READY_MADE, run_ready_made

        if args_list[1] in READY_MADE:
            return run_ready_made(args_list[1], args_list[2:])
    if args_list[:1] == ["check"] and len(args_list) >= 2 and not args_list[1].startswith("-"):
        from .ready_made import READY_MADE, check_ready_made

        if args_list[1] in READY_MADE:
            return check_ready_made(args_list[1], args_list[2:])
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
    return 0


def _check_directory(path: str, what: str) -> None:
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigurationError(f"the {what} directory {path!r} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise ConfigurationError(f"cannot create the {what} directory {path!r} ({err.strerror or err})") from None


def _campaign(args: argparse.Namespace) -> int:
    from .campaign import CampaignSettings, LocalEngine, RayEngine, ResultStore, resolve, run_campaign, summarize, write_plots
    from .campaign.store import read_results
    from .estimator import steps_in
    from .simulation import StopRequest, check_output_path, handle_signals, write_json

    # Everything is checked before anything is written.
    settings = CampaignSettings(
        scenario=args.scenario, episodes=args.episodes, seed=args.seed, modes=tuple(args.modes), duration=args.duration,
        randomize_gain=args.randomize_gain, solver=args.solver,
    )
    randomizer = resolve(settings.scenario)
    probe = randomizer.build(randomizer.draw(0, settings.episode_seed(0), settings.randomize_gain), settings.modes[0], settings.solver)
    steps_in(settings.duration, probe.loop.dynamics.dt, "--duration")
    if args.engine == "ray":
        engine: LocalEngine | RayEngine = RayEngine(workers=args.workers, address=args.address)
    else:
        if args.address is not None:
            raise ConfigurationError("--address is for --engine ray")
        engine = LocalEngine(workers=args.workers)
    if args.summary:
        check_output_path(args.summary, "summary")
    if args.plots:
        import importlib.util

        if importlib.util.find_spec("matplotlib") is None:
            raise ConfigurationError("--plots needs matplotlib: pip install 'iclsafe[plots]'")
        _check_directory(args.plots, "plots")
    store = ResultStore(args.results, settings)
    done = store.check(args.resume)

    stop = StopRequest()
    try:
        with handle_signals(stop):
            outcome = run_campaign(settings, store, engine, done=done, stop=stop, progress=False if args.no_progress else None)
    except KeyboardInterrupt:
        print(f"{PROG} campaign: interrupted; the rows finished so far are in {args.results} (--resume continues)", file=sys.stderr)
        return 130
    _, rows = read_results(args.results)
    report = summarize(settings, rows)
    print(f"{settings.scenario}: {outcome.ran} runs in {outcome.wall_time_s:.1f} s with {engine.name} x{engine.workers}"
          + (f" ({outcome.skipped} already in the file)" if outcome.skipped else "") + f"; results in {args.results}")
    print(report.table())
    if args.summary:
        write_json({**report.to_dict(), "wall_time_s": outcome.wall_time_s, "engine": engine.name, "workers": engine.workers}, args.summary)
        print(f"summary written to {args.summary}")
    if args.plots:
        for path in write_plots(settings, rows, args.plots):
            print(f"plot written to {path}")
    if outcome.interrupted is not None:
        print(f"{PROG} campaign: interrupted by {outcome.interrupted}; {outcome.rows} of {outcome.total} rows are in "
              f"{args.results}; --resume continues", file=sys.stderr)
        return 128 + int(getattr(signal, outcome.interrupted, signal.SIGINT))
    return 0


def _replay(args: argparse.Namespace) -> int:
    import numpy as np

    from .campaign import run_unit
    from .campaign.row import NOT_REPRODUCED, ARROW_TYPES
    from .campaign.store import read_results
    from .simulation import check_output_path

    settings, rows = read_results(args.results)
    if args.mode not in [m.value for m in Mode] or args.mode not in settings.modes:
        raise ConfigurationError(f"mode {args.mode!r} is not one of this campaign's modes: {' '.join(settings.modes)}")
    matching = [r for r in rows if r.episode == args.episode and r.mode == args.mode]
    if not matching:
        raise ConfigurationError(
            f"{args.results!r} has no row for episode {args.episode} in mode {args.mode} (episodes 0..{settings.episodes - 1}; "
            "a campaign that was stopped may not have run it yet)"
        )
    row = matching[0]
    seed = np.random.SeedSequence(row.seed_entropy, spawn_key=tuple(row.seed_spawn_key))
    if tuple(seed.spawn_key) != tuple(settings.episode_seed(row.episode).spawn_key) or seed.entropy != settings.seed:
        raise ConfigurationError(f"the row's seed {row.seed_entropy} {list(row.seed_spawn_key)} is not episode {row.episode}'s of this campaign")
    if args.rrd:
        check_output_path(args.rrd, "recording")
    again = run_unit(settings, row.episode, row.mode, rrd=args.rrd)
    differ = row.mismatches(again)
    a, b = row.to_dict(), again.to_dict()
    print(f"replay of episode {row.episode} [{row.mode}] of {settings.scenario} (seed {row.seed_entropy}, spawn key {list(row.seed_spawn_key)})")
    for name in ARROW_TYPES:
        mark = "" if name in NOT_REPRODUCED else ("  ** differs **" if name in differ else "")
        print(f"  {name:24s} {_short(a[name]):>28s}  {_short(b[name]):>28s}{mark}")
    if args.rrd:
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
