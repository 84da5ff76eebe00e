"""The argument parser of the ``iclsafe`` command and the demos: one-line errors, and every flag given once.

argparse's own parser prints the usage block before an error, and keeps the last value of a flag given
twice (``--duration 1 --duration 2`` runs 2 s; the first is dropped without a word). :class:`Parser`
prints ``PROG: error: ...`` in one line (exit 2) and refuses a flag given twice, naming both values;
flags meant to repeat (``--change``, ``--payload-change``: ``action="append"``) collect every value.

Light on purpose (the standard library only): the campaign driver uses it without loading the simulation stack.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any, NoReturn


def _shown(option: str | None, values: Any) -> str:
    if values is None or (isinstance(values, list) and not values):
        return str(option)
    if isinstance(values, list):
        values = " ".join(map(str, values))
    return f"{option} {values}"


def _given_once(base: type[argparse.Action]) -> type[argparse.Action]:
    """``base`` that refuses its flag a second time in one parse (one line, naming both)."""

    class Once(base):  # type: ignore[valid-type, misc]
        def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option_string: str | None = None) -> None:
            given = getattr(parser, "given", None)
            if option_string is not None and isinstance(given, dict):
                shown = _shown(option_string, values)
                if self.dest in given:
                    parser.error(f"{'/'.join(self.option_strings)} is given twice ({given[self.dest]!r} and {shown!r}); give it once")
                given[self.dest] = shown
            super().__call__(parser, namespace, values, option_string)

    Once.__name__ = f"Once{base.__name__}"
    return Once


_ONCE: dict[str, type[argparse.Action]] = {
    "store": _given_once(argparse._StoreAction),
    "store_const": _given_once(argparse._StoreConstAction),
    "store_true": _given_once(argparse._StoreTrueAction),
    "store_false": _given_once(argparse._StoreFalseAction),
}


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``PROG: error: ...``, exit 2) instead of the usage block, and each flag
    given at most once (``append`` flags repeat by design)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        for name, action in _ONCE.items():
            self.register("action", name, action)
        self.register("action", None, _ONCE["store"])  # what add_argument uses without an action
        self.given: dict[str, str] | None = None

    def parse_known_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> Any:  # type: ignore[override]
        self.given = {}
        try:
            return super().parse_known_args(args, namespace)
        finally:
            self.given = None

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")
