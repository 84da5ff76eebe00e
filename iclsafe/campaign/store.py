"""The results file: one Parquet file of rows, appended to as runs finish, that survives a kill.

Layout: ``FILE.parquet`` holds the consolidated rows; while a campaign runs, each flush writes one
complete part file ``FILE.parquet.parts/part-NNNNNN.parquet`` (written to a temporary name, then
renamed: a part is either absent or whole). At the end, and after SIGINT/SIGTERM, the parts are
consolidated into ``FILE.parquet`` (again through a temporary file and an atomic rename, with every
earlier row) and removed. After a hard kill (SIGKILL, power loss) the parts stay; reading the file
and ``--resume`` take them into account. Every file carries the campaign's settings as schema
metadata (key ``iclsafe.campaign``).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..exceptions import ConfigurationError
from ..simulation import check_output_path
from .row import ARROW_TYPES, EpisodeRow, rows_to_table
from .settings import CampaignSettings

METADATA_KEY = b"iclsafe.campaign"


def parts_dir(path: Path) -> Path:
    """Where the part files of ``path`` go."""
    return path.with_name(path.name + ".parts")


def _read_one(path: Path) -> tuple[CampaignSettings, pa.Table]:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise ConfigurationError(f"{str(path)!r} is not a readable Parquet file ({' '.join(str(err).split())})") from None
    meta = table.schema.metadata or {}
    if METADATA_KEY not in meta:
        raise ConfigurationError(f"{str(path)!r} is not an iclsafe campaign results file (no {METADATA_KEY.decode()} metadata)")
    try:
        data = json.loads(meta[METADATA_KEY])
    except ValueError:
        raise ConfigurationError(f"{str(path)!r} has unreadable campaign metadata") from None
    missing = [name for name in ARROW_TYPES if name not in table.column_names]
    if missing:
        raise ConfigurationError(f"{str(path)!r} lacks the columns {missing} of this iclsafe's results format")
    return CampaignSettings.from_metadata(data), table


def read_results(path: str | Path) -> tuple[CampaignSettings, list[EpisodeRow]]:
    """The settings and every row of a results file (with its leftover parts), one row per (episode, mode), sorted.

    Raises:
        ConfigurationError: Not a results file, unreadable, or parts of another campaign.
    """
    path = Path(path)
    sources = ([path] if path.exists() else []) + _part_files(path)
    if not sources:
        raise ConfigurationError(f"results file {str(path)!r} does not exist")
    settings: CampaignSettings | None = None
    rows: dict[tuple[int, str], EpisodeRow] = {}
    for source in sources:
        found, table = _read_one(source)
        if settings is None:
            settings = found
        elif settings.differences(found):
            raise ConfigurationError(f"{str(source)!r} belongs to another campaign than {str(path)!r}: {'; '.join(settings.differences(found))}")
        for record in table.select(list(ARROW_TYPES)).to_pylist():
            row = EpisodeRow.from_dict(record)
            rows.setdefault(row.key, row)
    assert settings is not None
    order = {m: k for k, m in enumerate(settings.modes)}
    return settings, sorted(rows.values(), key=lambda r: (r.episode, order.get(r.mode, len(order)), r.mode))


def _part_files(path: Path) -> list[Path]:
    directory = parts_dir(path)
    return sorted(directory.glob("part-*.parquet")) if directory.is_dir() else []


class ResultStore:
    """Appends rows of one campaign to a results file (see the module docstring for the layout).

    Args:
        path: ``FILE.parquet``.
        settings: The campaign; its metadata goes into every file written.
    """

    def __init__(self, path: str | Path, settings: CampaignSettings) -> None:
        self.path = Path(path)
        self.settings = settings
        self._metadata = {METADATA_KEY: json.dumps(settings.metadata(), sort_keys=True).encode()}
        self._next_part = 0

    def check(self, resume: bool) -> set[tuple[int, str]]:
        """Check the file before anything runs; returns the (episode, mode) pairs already finished. Writes nothing.

        Raises:
            ConfigurationError: The path cannot be written; the file (or its parts) exists without
                ``resume``; with ``resume``, the file belongs to another campaign (names the fields).
        """
        check_output_path(self.path, "results")
        parts = parts_dir(self.path)
        if parts.exists() and not parts.is_dir():
            raise ConfigurationError(f"{str(parts)!r} exists and is not a directory; it is where the results' parts go")
        exists = self.path.exists() or bool(_part_files(self.path))
        if not exists:
            return set()
        if not resume:
            raise ConfigurationError(
                f"results file {str(self.path)!r} already exists; --resume continues its campaign, or choose another path"
            )
        found, rows = read_results(self.path)
        differences = self.settings.differences(found)
        if differences:
            raise ConfigurationError(
                f"results file {str(self.path)!r} is of another campaign ({'; '.join(differences)}); "
                "--resume needs the same scenario, episodes, seed, modes, duration, --randomize-gain and solver"
            )
        self._next_part = len(_part_files(self.path))
        return {r.key for r in rows}

    def append(self, rows: list[EpisodeRow]) -> None:
        """Write ``rows`` as one new part file (complete on disk when this returns)."""
        if not rows:
            return
        directory = parts_dir(self.path)
        directory.mkdir(exist_ok=True)
        while True:
            target = directory / f"part-{self._next_part:06d}.parquet"
            self._next_part += 1
            if not target.exists():
                break
        _write_atomically(rows_to_table(rows, self._metadata), target)

    def consolidate(self) -> int:
        """Merge the file and its parts into ``FILE.parquet`` (atomic replace) and remove the parts; returns the row count."""
        if not self.path.exists() and not _part_files(self.path):
            return 0
        _, rows = read_results(self.path)
        _write_atomically(rows_to_table(rows, self._metadata), self.path)
        shutil.rmtree(parts_dir(self.path), ignore_errors=True)
        return len(rows)


def _write_atomically(table: pa.Table, target: Path) -> None:
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        pq.write_table(table, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
