"""Names of a package loaded on first use (PEP 562), so that importing the package loads only what is asked for."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, where: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for the package named ``package``: each name of ``where`` is imported, on first use,
    from the module ``where[name]`` (a module of the package, ``"store"``, or any module relative to it, with its
    dots: ``"..episode"``) and then kept in the package's namespace.

    Use in a package's ``__init__.py``: ``__getattr__, __dir__ = lazy_exports(__name__, _WHERE)``, with the same
    names imported under ``TYPE_CHECKING`` for the type checker.
    """
    module = sys.modules[package]

    def __getattr__(name: str) -> Any:
        if name in where:
            target = where[name]
            value = getattr(importlib.import_module(target if target.startswith(".") else f".{target}", package), name)
            setattr(module, name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(vars(module)) | set(where))

    return __getattr__, __dir__
