"""The ready-made scenarios, registered in one place (:data:`NAMES`), and their commands.

A ready-made scenario is one module, ``iclsafe/scenarios/NAME.py``: its settings (a frozen dataclass),
its builder, its campaign randomizer and its :data:`ENTRY` (an :class:`~iclsafe.scenarios.entry.ReadyMade`:
its flags, how they build it, what to print after a run). Its name in :data:`NAMES` is all the rest
needs: ``iclsafe run NAME`` and ``iclsafe check NAME`` (:func:`run_ready_made`, :func:`check_ready_made`,
both through :func:`iclsafe.cli.run_demo`, so every demo and ``iclsafe run`` share one command line),
``iclsafe campaign NAME`` (:data:`iclsafe.campaign.BUILT_IN`) and a ``demos/NAME.py`` of two lines.

This module imports nothing heavy until a scenario is asked for: the campaign driver reads :data:`NAMES`
without loading the simulation stack.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .scenarios.entry import ReadyMade

NAMES = ("point_mass", "two_link_arm", "paper_example", "light_arm", "panda", "payload", "gen3")
"""The ready-made scenarios, in the order the commands list them; each is the module ``iclsafe.scenarios.<name>``."""


@lru_cache(maxsize=1)
def ready_made() -> dict[str, "ReadyMade"]:
    """``{name: ReadyMade}`` of every scenario in :data:`NAMES` (imports their modules on the first call)."""
    return {name: entry(name) for name in NAMES}


def entry(name: str) -> "ReadyMade":
    """The :class:`~iclsafe.scenarios.entry.ReadyMade` of scenario ``name`` of :data:`NAMES`.

    Raises:
        KeyError: ``name`` is not in :data:`NAMES` (the message lists them).
    """
    if name not in NAMES:
        raise KeyError(f"no ready-made scenario {name!r} (ready-made: {', '.join(NAMES)})")
    found: ReadyMade = importlib.import_module(f".scenarios.{name}", __package__).ENTRY
    if found.name != name:
        raise RuntimeError(f"iclsafe.scenarios.{name}.ENTRY is named {found.name!r}, not {name!r}")
    return found


def no_rendering() -> None:
    """Tell MuJoCo, before it is imported, that this process does not render (``MUJOCO_GL=disable`` unless the
    environment says otherwise): its import then skips loading GLFW, some 50 ms of every command's start. The
    commands call it; nothing in iclsafe renders with MuJoCo."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "disable")


def run_ready_made(name: str, argv: Sequence[str] | None, *, prog: str | None = None) -> int:
    """Run ready-made scenario ``name`` with command-line flags ``argv``; returns the exit status (see :func:`iclsafe.cli.run_demo`)."""
    no_rendering()
    from .cli import run_demo

    spec = entry(name)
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
    no_rendering()
    from .cli import build_parser
    from .exceptions import IclSafeError
    from .scenarios.check import CHECK_DURATION

    spec = entry(name)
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
