"""From a campaign's SCENARIO argument to its :class:`ScenarioRandomizer`."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from functools import lru_cache

from ..exceptions import ConfigurationError
from ..ready_made import ready_made
from ..scenarios.randomizer import ScenarioRandomizer

BUILT_IN: dict[str, Callable[[], ScenarioRandomizer]] = {name: entry.randomizer for name, entry in ready_made().items()}
"""The ready-made scenarios' randomizers (each defined in its scenario's module, :data:`iclsafe.ready_made.NAMES`)."""


@lru_cache(maxsize=8)
def resolve(scenario: str) -> ScenarioRandomizer:
    """The randomizer of ``scenario``: a built-in name, or ``module:factory`` (``factory()`` returns a
    :class:`ScenarioRandomizer`; the module must be importable wherever the episodes run). Cached per process.

    Raises:
        ConfigurationError: Unknown name, a module or attribute that cannot be imported, or a factory
            that does not give a ``ScenarioRandomizer`` (one line, naming what is valid).
    """
    if scenario in BUILT_IN:
        return BUILT_IN[scenario]()
    valid = f"valid: {', '.join(BUILT_IN)} or module:factory (a callable returning an iclsafe.campaign.ScenarioRandomizer)"
    module_name, sep, attr = scenario.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigurationError(f"unknown scenario {scenario!r}; {valid}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigurationError(f"scenario {scenario!r}: cannot import module {module_name!r} ({err}); {valid}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ConfigurationError(f"scenario {scenario!r}: module {module_name!r} has no callable {attr!r}; {valid}")
    randomizer = factory() if not isinstance(factory, ScenarioRandomizer) else factory
    if not isinstance(randomizer, ScenarioRandomizer):
        raise ConfigurationError(
            f"scenario {scenario!r}: {attr}() returned {type(randomizer).__name__}, not an iclsafe.campaign.ScenarioRandomizer"
        )
    return randomizer
