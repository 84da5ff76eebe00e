"""What a ready-made scenario registers: its command (flags, builder, what to print after) and its randomizer.

A ready-made scenario is one module of this package (``point_mass.py`` is the model to copy): its
settings (a frozen dataclass), its builder (``settings -> Scenario``), its campaign randomizer (a
:class:`~iclsafe.scenarios.randomizer.ScenarioRandomizer`) and one :class:`ReadyMade` named
``ENTRY`` that ties them to the command line. Its name in :data:`iclsafe.ready_made.NAMES`
registers it everywhere at once: ``iclsafe run NAME``, ``iclsafe check NAME``, ``iclsafe campaign
NAME`` and ``demos/NAME.py`` (which only calls :func:`iclsafe.ready_made.run_ready_made`).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .randomizer import ScenarioRandomizer
    from .scenario import RunResult, Scenario

CONFIG_FLAGS = ("icl_gain", "icl_rate", "window", "sample_period", "theta_hat_0", "initial_q", "icl_bound", "self_check")
"""The settings fields every ready-made command sets from its flags (``--icl-gain`` -> ``icl_gain`` ...)."""


@dataclass(frozen=True)
class ReadyMade:
    """One ready-made scenario, as the commands and campaigns see it.

    Attributes:
        name: The scenario's name on the command line (``iclsafe run NAME``) and in campaigns.
        description: One line for ``--help``.
        build: ``build(args, mode) -> Scenario`` from the parsed flags (:func:`iclsafe.cli.build_parser`'s plus
            ``add_arguments``').
        randomizer: ``randomizer() -> ScenarioRandomizer``: the campaign's episodes of the scenario.
        default_duration: Simulated seconds when ``--duration`` is not given.
        default_model: The MJCF ``--model`` defaults to (``None``: the scenario has no MJCF).
        add_arguments: Adds the scenario's own flags to the parser.
        after_run: Called with the flags and the results of a completed run.
        keep_trace: Whether (or, as a function of the flags, when) the runs keep their whole trace.
    """

    name: str
    description: str
    build: Callable[[argparse.Namespace, str], "Scenario"]
    randomizer: Callable[[], "ScenarioRandomizer"]
    default_duration: float
    default_model: str | None = None
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    after_run: Callable[[argparse.Namespace, dict[str, "RunResult"]], None] | None = None
    keep_trace: Callable[[argparse.Namespace], bool] | bool = False


def config_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The scenario-settings fields set on the command line (``--icl-gain`` -> ``icl_gain`` ...), :data:`CONFIG_FLAGS`."""
    out: dict[str, Any] = {}
    for name in CONFIG_FLAGS:
        value = getattr(args, name, None)
        if value is not None:
            out[name] = tuple(value) if isinstance(value, list) else value
    return out


def scale_free_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """:func:`config_overrides` for a scenario whose default gain is the scale-free ``icl_rate``: an explicit
    ``--icl-gain`` (without ``--icl-rate``) replaces that rate."""
    overrides = config_overrides(args)
    if getattr(args, "icl_gain", None) is not None and getattr(args, "icl_rate", None) is None:
        overrides["icl_rate"] = None
    return overrides


def nominal_knows_truth_flag(help_text: str) -> Callable[[argparse.ArgumentParser], None]:
    """``add_arguments`` that adds ``--nominal-knows-truth`` with ``help_text``."""

    def add(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--nominal-knows-truth", action="store_true", help=help_text)

    return add


KNOWS_TRUTH_HELP = "the nominal controller uses the true parameters (the filter never does)"
"""The help of ``--nominal-knows-truth`` in most ready-made scenarios."""
