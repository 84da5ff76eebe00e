"""The memory of this machine and process, for the size rules and their messages.

Light on purpose (the standard library only): the campaign driver uses it without loading the simulation stack.
"""

from __future__ import annotations

import os


MEMORY_FRACTION = 0.75
"""A run is refused up front when its estimated memory (a campaign's: of its runs at once) exceeds this fraction of
the memory available now (``MemAvailable``)."""


def available_memory() -> int | None:
    """Memory available to a new allocation now [bytes] (``MemAvailable`` on Linux), or ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def size_text(n: float) -> str:
    """``n`` bytes for a person (``"1.5 GB"``)."""
    for unit, scale in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def address_space_limit() -> int | None:
    """This process's address-space limit [bytes] (``ulimit -v``, ``prlimit --as``), or ``None`` if it has none."""
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    except (ImportError, OSError, ValueError):
        return None
    return None if soft == resource.RLIM_INFINITY else int(soft)
