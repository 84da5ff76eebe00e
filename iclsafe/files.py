"""Output files written safely: checked before anything runs, and replaced only by complete ones.

Light on purpose (the standard library only): the campaign driver uses it without loading the
simulation stack. ``iclsafe.simulation`` re-exports both functions.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from .exceptions import ConfigurationError


def finite_or_none(data: Any) -> Any:
    """``data`` with every NaN or infinite float (also inside dicts, lists, tuples) replaced by ``None``.

    Containers with nothing to replace are returned as they are (no copy: the 0.1 s series of
    a long run is not duplicated).
    """
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        cleaned = {k: finite_or_none(v) for k, v in data.items()}
        return data if all(cleaned[k] is v for k, v in data.items()) else cleaned
    if isinstance(data, (list, tuple)):
        if all(type(v) is float and math.isfinite(v) for v in data) or not data:
            return data
        return [finite_or_none(v) for v in data]
    return data


def partial_path(path: str | Path) -> Path:
    """Where the recording of ``path`` is written until it is complete (``.<name>.partial`` next to it)."""
    path = Path(path)
    return path.with_name(f".{path.name}.partial")


def check_output_path(path: str | Path, what: str) -> Path:
    """Check that ``path`` can receive an output file, before anything runs.

    The path must not be a directory or an existing non-regular file (a device, a fifo:
    the atomic replace would swap it out), its directory must exist or be creatable
    (it is created) and a file must be creatable there (tried with a temporary file).

    Args:
        path: The output file.
        what: What it is, for the message (``"recording"``, ``"summary"``).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        ConfigurationError: One line naming the path and what is wrong.
    """
    p = Path(path)
    if not str(path):
        raise ConfigurationError(f"the {what} path is empty; give a file name")
    if p.is_dir():
        raise ConfigurationError(f"the {what} path {str(p)!r} is a directory; give a file name inside it")
    if p.exists() and not p.is_file():
        raise ConfigurationError(f"the {what} path {str(p)!r} exists and is not a regular file; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigurationError(
            f"cannot write the {what} {str(p)!r}: its directory {str(parent)!r} cannot be created ({err.strerror or err})"
        ) from None
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
    except OSError as err:
        raise ConfigurationError(
            f"cannot write the {what} {str(p)!r}: no file can be created in {str(parent)!r} ({err.strerror or err})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return p


def write_json(data: Any, path: str | Path) -> None:
    """Write ``data`` as JSON atomically: an existing file is replaced only by a complete new one.

    NaN and infinities are written as ``null`` (JSON has no such numbers).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    data = finite_or_none(data)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=directory)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2, allow_nan=False)  # streamed: no copy of the text in memory
            f.write("\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
