"""The (episode, mode) units of a campaign: which are done, and the ones still to run, generated lazily.

A campaign of ``N`` episodes in ``M`` modes has ``N * M`` units. The driver keeps one byte per
unit (:class:`UnitStates`) and generates the pending units from it on demand
(:class:`PendingUnits`), so its memory does not grow with a list of units: 10^6 units cost 1 MB.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .settings import CampaignSettings

Unit = tuple[int, str]
"""``(episode, mode)``."""

NOT_RUN, DONE, ERROR = 0, 1, 2
"""A unit's state: no row yet; a row with numbers (``completed`` or ``stopped``); an ``error`` row."""

_CHUNK = 1 << 16


class UnitStates:
    """One byte per unit: :data:`NOT_RUN`, :data:`DONE` or :data:`ERROR`, in ``(episode, mode)`` order.

    Args:
        settings: The campaign (its episodes and modes).
    """

    def __init__(self, settings: CampaignSettings) -> None:
        self.modes = tuple(settings.modes)
        self.state = np.zeros((settings.episodes, len(self.modes)), dtype=np.uint8)

    @staticmethod
    def bytes_per_unit() -> int:
        return 1

    def mark(self, episodes: Any, modes: Any, statuses: Any) -> None:
        """Record rows: ``episodes`` (ints), ``modes`` (names) and ``statuses`` (``completed``/``stopped``/``error``),
        array-likes (or Arrow arrays) of one length; later calls overwrite earlier ones (a newer row
        replaces an older one). Vectorised: no Python object per row."""
        if isinstance(episodes, (pa.Array, pa.ChunkedArray)):
            episodes_a = np.asarray(episodes.to_numpy(zero_copy_only=False) if isinstance(episodes, pa.Array) else episodes.to_numpy(), dtype=np.int64)
        else:
            episodes_a = np.asarray(list(episodes), dtype=np.int64)
        if not episodes_a.size:
            return
        column = pc.index_in(_arrow(modes), value_set=pa.array(list(self.modes), type=pa.string()))
        columns = np.asarray(pc.fill_null(column, -1).to_numpy(zero_copy_only=False), dtype=np.int64)
        error = np.asarray(pc.fill_null(pc.equal(_arrow(statuses), "error"), False).to_numpy(zero_copy_only=False), dtype=bool)
        values = np.where(error, ERROR, DONE).astype(np.uint8)
        ok = (columns >= 0) & (episodes_a >= 0) & (episodes_a < self.state.shape[0])
        self.state[episodes_a[ok], columns[ok]] = values[ok]

    def count(self, value: int) -> int:
        return int(np.count_nonzero(self.state == value))

    def done_keys(self) -> set[Unit]:
        """The units with a row (any status), as a set (small campaigns and tests only)."""
        e, m = np.nonzero(self.state != NOT_RUN)
        return {(int(i), self.modes[int(j)]) for i, j in zip(e, m)}

    def pending(self, retry_errors: bool = True) -> "PendingUnits":
        """The units still to run: no row yet, and (``retry_errors``) the error rows."""
        return PendingUnits(self, retry_errors)


class PendingUnits:
    """The units to run, in ``(episode, mode)`` order, generated lazily from a :class:`UnitStates`.

    ``len()`` is their count (when made); iterating yields ``(episode, mode)`` tuples, read from the
    states chunk by chunk of 65536 units.
    """

    def __init__(self, states: UnitStates, retry_errors: bool = True) -> None:
        self.states = states
        self.retry_errors = retry_errors
        flat = states.state.reshape(-1)
        self._count = int(np.count_nonzero(flat == NOT_RUN)) + (int(np.count_nonzero(flat == ERROR)) if retry_errors else 0)

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[Unit]:
        flat = self.states.state.reshape(-1)
        modes = self.states.modes
        m = len(modes)
        for start in range(0, flat.size, _CHUNK):
            block = flat[start:start + _CHUNK]
            todo = (block == NOT_RUN) | (block == ERROR) if self.retry_errors else block == NOT_RUN
            for k in np.flatnonzero(todo).tolist():
                e, j = divmod(start + k, m)
                yield (e, modes[j])


def _arrow(values: Any) -> Any:
    if isinstance(values, (pa.Array, pa.ChunkedArray)):
        return values
    return pa.array(list(values), type=pa.string())


def pending_from_done(settings: CampaignSettings, done: set[Unit] | None) -> PendingUnits:
    """The units not in ``done`` (the older ``run_campaign(done=...)`` form)."""
    states = UnitStates(settings)
    if done:
        keys = sorted(done)
        states.mark([e for e, _ in keys], [m for _, m in keys], ["completed"] * len(keys))
    return states.pending(retry_errors=False)
