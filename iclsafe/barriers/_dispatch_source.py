"""Writes :mod:`iclsafe.barriers._kind_dispatch`, the row kernels' dispatch on a barrier's ``kind``, from the registry.

Numba compiles a call only to a function it knows when it compiles, so the dispatch is a chain of
``if kind == ...`` over the package's compiled barriers (:attr:`CompiledBarrier.registry`). That
chain used to be generated when the package was imported and written to ``barriers/__pycache__``
or, in a read-only install, to a fixed folder in the temporary directory whose owner nobody
checked; Python then imported it and the bytecode beside it, so another user of the machine who
made that folder first had their code run by whoever imported iclsafe (root too). Now the chain is
ordinary source, generated here by a developer and checked in:

    python -m iclsafe.barriers._dispatch_source          # rewrite iclsafe/barriers/_kind_dispatch.py
    python -m iclsafe.barriers._dispatch_source --check  # exit 1 if the file is not what it would write

Nothing is generated or written at run time. :mod:`iclsafe.barriers.dispatch` refuses to import a
checked-in dispatch that does not match the registry (a barrier added without regenerating), and
``tests/test_dispatch_source.py`` asserts the file equals :func:`dispatch_source` of the registry,
so the two cannot drift. This module imports only the barriers, never the generated file, so it
still runs when the generated file is stale or broken.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .barrier import CompiledBarrier

GENERATED = Path(__file__).resolve().with_name("_kind_dispatch.py")
"""The checked-in dispatch module this writes."""

_HERE = __package__ or "iclsafe.barriers"  # the generated module's package (also when run with -m)
_ROLES = (("value", "value_kernel", "params, y, k"), ("gradient", "gradient_kernel", "params, y, k, g"),
          ("bounds", "bounds_kernel", "params, y, k, radius"))


def package_barriers() -> dict[int, type[CompiledBarrier]]:
    """The package's compiled barriers by kind (those of ``iclsafe.barriers`` and any other iclsafe module).

    A :class:`CompiledBarrier` of the user's own, outside the package, is registered but not dispatched
    on: the package's cached row kernels are compiled against this dispatch, which must not depend on
    what a program defined before importing them (the rows evaluate it through its Python methods).
    """
    import iclsafe.barriers  # noqa: F401 - registers every built-in compiled barrier

    return {kind: cls for kind, cls in sorted(CompiledBarrier.registry.items()) if cls.__module__.startswith("iclsafe.")}


def kernel_name(kernel: Callable[..., Any]) -> tuple[str, str]:
    """``(module, name)`` of a kernel (a Numba dispatcher or, with the JIT disabled, the function)."""
    function = getattr(kernel, "py_func", kernel)
    module, name = function.__module__, function.__name__
    if getattr(sys.modules.get(module), name, None) is not kernel:
        raise TypeError(f"kernel {module}.{name} must be a top-level function of its module to be dispatched on")
    return module, name


def _relative(module: str) -> str:
    """``module`` as a relative import from ``iclsafe.barriers`` (``.disk``, ``..parameters.ball``)."""
    here, there = _HERE.split("."), module.split(".")
    common = 0
    while common < min(len(here), len(there)) and here[common] == there[common]:
        common += 1
    if common == 0:
        raise TypeError(f"kernel module {module} is outside the package; only iclsafe's kernels are dispatched on")
    return "." * (len(here) - common + 1) + ".".join(there[common:])


def dispatch_source(registry: dict[int, type[CompiledBarrier]]) -> str:
    """The dispatch module's source for ``registry`` (kinds in increasing order; the last kind is the default).

    The imports are relative (``from .._jit import jit``) so that the kernel cache guard
    (:func:`iclsafe._jit.guard_cache`) counts the file as a kernel source: a change of any kernel
    source clears every cached kernel, the dispatch's too (Numba alone would keep the old callee).
    """
    kinds = sorted(registry)
    if not kinds:
        raise ValueError("no compiled barrier is registered: there is nothing to dispatch on")
    imports = []
    for kind in kinds:
        for role, attribute, _ in _ROLES:
            module, name = kernel_name(getattr(registry[kind], attribute))
            imports.append(f"from {_relative(module)} import {name} as {role}_{kind}  # {registry[kind].__name__}")
    lines = ['"""The row kernels\' dispatch on a compiled barrier\'s ``kind``: generated, do not edit.', "",
             "Written by ``python -m iclsafe.barriers._dispatch_source`` from the registered compiled barriers",
             "(see that module for why it is checked-in source and not generated at run time);",
             "``tests/test_dispatch_source.py`` fails when this file is not what it would write.", '"""', "",
             "from .._jit import jit", *imports, "", f"KINDS = {tuple(kinds)!r}",
             '"""The kinds compiled into the dispatch, in increasing order."""']
    calls = (("barrier_value", "value", "return "), ("barrier_gradient", "gradient", ""), ("derivative_bounds", "bounds", "return "))
    for function, role, ret in calls:
        arguments = next(a for r, _, a in _ROLES if r == role)
        lines += ["", "", "@jit", f"def {function}(kind, {arguments}):  # type: ignore[no-untyped-def]"]
        for kind in kinds[:-1]:
            lines += [f"    if kind == {kind}:", f"        {ret}{role}_{kind}({arguments})"]
            if not ret:
                lines.append("        return")
        lines.append(f"    {ret}{role}_{kinds[-1]}({arguments})")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write :data:`GENERATED` (or, with ``--check``, report whether it is up to date)."""
    parser = argparse.ArgumentParser(prog="python -m iclsafe.barriers._dispatch_source", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="do not write; exit 1 if the checked-in file differs")
    args = parser.parse_args(argv)
    source = dispatch_source(package_barriers())
    current = GENERATED.read_text(encoding="utf-8") if GENERATED.exists() else None
    if args.check:
        if current != source:
            print(f"{GENERATED} is not what the registry generates: run python -m iclsafe.barriers._dispatch_source", file=sys.stderr)
            return 1
        return 0
    if current != source:
        GENERATED.write_text(source, encoding="utf-8")
        print(f"wrote {GENERATED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
