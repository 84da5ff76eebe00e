"""The results file: one Parquet file of rows, appended to as runs finish, that nothing can lose or poison.

Layout, next to the results file's real path (a symlink given as ``--results`` is followed, never
replaced):

- ``FILE.parquet``: the consolidated rows, one per (episode, mode), sorted;
- ``FILE.parquet.parts/part-N.parquet``: while a campaign runs, each flush writes one complete part
  file; it appears under its name only once complete and is never overwritten (linked into
  place, ``link`` fails if the name exists);
- ``FILE.parquet.lock``: the writer's lock (:mod:`iclsafe.campaign.lock`): one writer per file.

At the end, and after SIGINT/SIGTERM, the parts are consolidated into ``FILE.parquet`` (written
completely, then renamed over it) and removed. Every file is written as an anonymous file
(``O_TMPFILE``) and linked into place once complete, so a kill or a full disk at any moment
leaves no temporary file; where the file system cannot do that, a ``.NAME.PID.tmp`` file is used
and the next writer removes any such leftover (it holds the lock, so none is in use). After a
hard kill (SIGKILL, power loss) the parts stay; reading the file and ``--resume`` take them into
account. A row read later replaces one read earlier for the same (episode, mode): the parts are
read in the order they were written, after the consolidated file (one :mod:`pyarrow.dataset` of
the files, one fragment each). Every file carries the campaign's settings as schema metadata
(key ``iclsafe.campaign``), checked file by file.
"""

from __future__ import annotations

import ctypes
import errno
import json
import os
import re
import shutil
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from ..exceptions import ConfigurationError, StorageError
from ..files import check_output_path
from .lock import WriterLock, lock_path
from .row import ARROW_TYPES, EpisodeRow, arrow_schema, rows_to_table
from .settings import FORMAT, CampaignSettings
from .units import UnitStates

METADATA_KEY = b"iclsafe.campaign"
_PART = re.compile(r"^part-(\d+)\.parquet$")


def parts_dir(path: Path) -> Path:
    """Where the part files of ``path`` go."""
    path = Path(path)
    return path.with_name(path.name + ".parts")


def real_path(path: str | Path) -> Path:
    """``path`` with every symlink resolved (also a dangling one: its target is where the file goes)."""
    return Path(os.path.realpath(path))


def output_paths(path: str | Path) -> dict[str, Path]:
    """Every path a campaign on the results file ``path`` writes: the file, its parts folder and its lock (real paths)."""
    results = real_path(path)
    return {"results": results, "parts": parts_dir(results), "lock": lock_path(results)}


def _settings_of(path: Path, schema: pa.Schema) -> CampaignSettings:
    meta = schema.metadata or {}
    if METADATA_KEY not in meta:
        raise ConfigurationError(f"{str(path)!r} is not an iclsafe campaign results file (no {METADATA_KEY.decode()} metadata)")
    try:
        data = json.loads(meta[METADATA_KEY])
    except ValueError:
        raise ConfigurationError(f"{str(path)!r} has unreadable campaign metadata") from None
    if isinstance(data, dict) and data.get("format") != FORMAT:
        raise ConfigurationError(
            f"{str(path)!r} is in results format {data.get('format')!r} of iclsafe {data.get('version', '?')}; this iclsafe "
            f"reads format {FORMAT} (its rows have more columns): rerun the campaign to another file"
        )
    missing = [name for name in ARROW_TYPES if name not in schema.names]
    if missing:
        raise ConfigurationError(f"{str(path)!r} lacks the columns {missing} of this iclsafe's results format")
    return CampaignSettings.from_metadata(data)


def _scan(sources: list[Path], columns: list[str]) -> Iterator[tuple[Path, CampaignSettings, pa.Table]]:
    """Each source's settings and rows (``columns``), in the order given: the files read as one Parquet dataset
    (:mod:`pyarrow.dataset`, one fragment per file), each fragment's schema metadata checked on its own.

    Raises:
        ConfigurationError: A source is not a results file or not readable (named).
    """
    fragments = {}
    try:
        dataset = ds.dataset([str(s) for s in sources], schema=arrow_schema(), format="parquet")
        fragments = {fragment.path: fragment for fragment in dataset.get_fragments()}
    except (OSError, pa.ArrowException) as err:
        raise ConfigurationError(f"results {[str(s) for s in sources]} are not readable Parquet files ({' '.join(str(err).split())})") from None
    for source in sources:
        try:
            fragment = fragments[str(source)]
            settings = _settings_of(source, fragment.physical_schema)
            table = fragment.to_table(columns=columns)
        except (OSError, pa.ArrowException) as err:
            raise ConfigurationError(f"{str(source)!r} is not a readable Parquet file ({' '.join(str(err).split())})") from None
        yield source, settings, table


def _part_files(path: Path) -> list[Path]:
    """The part files of ``path`` in the order they were written."""
    directory = parts_dir(path)
    if not directory.is_dir():
        return []
    found = []
    for entry in directory.iterdir():
        match = _PART.match(entry.name)
        if match:
            found.append((int(match.group(1)), entry))
    return [p for _, p in sorted(found)]


def _sources(path: Path) -> list[Path]:
    return ([path] if path.is_file() else []) + _part_files(path)


def _same_campaign(path: Path, first: CampaignSettings, source: Path, found: CampaignSettings) -> None:
    differences = first.differences(found)
    if differences:
        raise ConfigurationError(f"{str(source)!r} belongs to another campaign than {str(path)!r}: {'; '.join(differences)}")


def _mode_index(table: pa.Table, modes: tuple[str, ...]) -> np.ndarray:
    index = pc.index_in(table["mode"], value_set=pa.array(list(modes), type=pa.string()))
    return np.asarray(pc.fill_null(index, -1).to_numpy(zero_copy_only=False), dtype=np.int64)


def merge_tables(settings: CampaignSettings, tables: Iterable[pa.Table]) -> pa.Table:
    """The rows of ``tables`` (read in this order), one per (episode, mode), the later one kept, sorted."""
    schema = arrow_schema()
    parts = [t.select(list(ARROW_TYPES)).replace_schema_metadata(None).cast(schema) for t in tables]
    table = pa.concat_tables(parts) if parts else schema.empty_table()
    if not table.num_rows:
        return table
    m = len(settings.modes)
    mode = _mode_index(table, settings.modes)
    episode = np.asarray(table["episode"].to_numpy(), dtype=np.int64)
    key = np.where(mode >= 0, episode * m + mode, -1)
    n = key.size
    keys, first_reversed = np.unique(key[::-1], return_index=True)
    take = n - 1 - first_reversed  # the last occurrence of each key, in key order
    take = take[keys >= 0]
    return table.take(pa.array(take))


def read_table(path: str | Path) -> tuple[CampaignSettings, pa.Table]:
    """The settings and every row of a results file (with its leftover parts) as one Arrow table, sorted.

    Raises:
        ConfigurationError: Not a results file, unreadable, or parts of another campaign.
    """
    given = Path(path)
    path = real_path(given)
    sources = _sources(path)
    if not sources:
        raise ConfigurationError(f"results file {str(given)!r} does not exist")
    settings: CampaignSettings | None = None
    tables = []
    for source, found, table in _scan(sources, list(ARROW_TYPES)):
        if settings is None:
            settings = found
        _same_campaign(given, settings, source, found)
        tables.append(table)
    assert settings is not None
    return settings, merge_tables(settings, tables)


def table_rows(table: pa.Table) -> list[EpisodeRow]:
    """The rows of an Arrow table of results."""
    return [EpisodeRow.from_dict(record) for record in table.to_pylist()]


def read_results(path: str | Path) -> tuple[CampaignSettings, list[EpisodeRow]]:
    """The settings and every row of a results file (with its leftover parts), one row per (episode, mode), sorted.

    Raises:
        ConfigurationError: Not a results file, unreadable, or parts of another campaign.
    """
    settings, table = read_table(path)
    return settings, table_rows(table)


def read_row(path: str | Path, episode: int, mode: str) -> tuple[CampaignSettings, EpisodeRow | None]:
    """The settings and the row of ``(episode, mode)`` (``None`` if the file has none)."""
    settings, table = read_table(path)
    picked = table.filter(pc.and_(pc.equal(table["episode"], episode), pc.equal(table["mode"], mode)))
    rows = table_rows(picked)
    return settings, (rows[0] if rows else None)


class ResultStore:
    """Appends rows of one campaign to a results file (see the module docstring for the layout).

    :meth:`open` takes the writer's lock and checks the file; :meth:`append` writes a part;
    :meth:`consolidate` merges; :meth:`close` releases the lock. A context manager closes it.

    Args:
        path: ``FILE.parquet`` (a symlink is followed: the rows go to its target).
        settings: The campaign; its metadata goes into every file written.
    """

    def __init__(self, path: str | Path, settings: CampaignSettings) -> None:
        self.shown = str(path)
        self.path = real_path(path)
        self.settings = settings
        self._metadata = {METADATA_KEY: json.dumps(settings.metadata(), sort_keys=True).encode()}
        self._next_part = 0
        self.lock = WriterLock(self.path, self.shown)
        self.written_rows = 0
        """Rows this store wrote as parts (since it was opened)."""
        self._kept: dict[Path, int | None] = {}
        """Every part file on disk since the store was opened (read at open: ``None`` rows; written: its rows)."""
        self._lost: dict[Path, int | None] = {}
        """Those of them that vanished while the campaign ran (``consolidate`` names them)."""
        self._folder_vanished = False

    # ---------------------------------------------------------------- opening
    def open(self, resume: bool) -> UnitStates:
        """Take the lock, remove stale temporaries, and check the file; returns the state of every unit.

        Writes nothing but the lock file. Without ``resume`` an existing file (or parts) is refused;
        with ``resume`` a file of another campaign is refused, and a missing one starts the campaign.

        Raises:
            ConfigurationError: Another campaign holds the lock; the path cannot be written; the file
                exists without ``resume``; the file belongs to another campaign (names the fields).
        """
        check_output_path(self.path, "results")
        self._check_parts_dir()
        self.lock.acquire()
        try:
            self._remove_stale_temporaries()
            return self._states(resume)
        except BaseException:
            self.lock.release()
            raise

    def check(self, resume: bool) -> set[tuple[int, str]]:
        """The (episode, mode) pairs already in the file (any status), after the checks of :meth:`open`; takes no lock."""
        check_output_path(self.path, "results")
        self._check_parts_dir()
        return self._states(resume).done_keys()

    def close(self) -> None:
        """Release the lock (idempotent)."""
        self.lock.release()

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_parts_dir(self) -> None:
        parts = parts_dir(self.path)
        if parts.exists() and not parts.is_dir():
            raise ConfigurationError(f"{str(parts)!r} exists and is not a directory; it is where the results' parts go")

    def _states(self, resume: bool) -> UnitStates:
        states = UnitStates(self.settings)
        sources = _sources(self.path)
        if not sources:
            return states
        if not resume:
            raise ConfigurationError(
                f"results file {self.shown!r} already exists; --resume continues its campaign, or choose another path"
            )
        for _, found, table in _scan(sources, ["episode", "mode", "status"]):
            differences = self.settings.differences(found)
            if differences:
                raise ConfigurationError(
                    f"results file {self.shown!r} is of another campaign ({'; '.join(differences)}); "
                    "--resume needs the same scenario, episodes, seed, modes, duration, --randomize-gain and solver"
                )
            states.mark(table["episode"], table["mode"], table["status"])
        parts = _part_files(self.path)
        self._next_part = int(_PART.match(parts[-1].name).group(1)) + 1 if parts else 0  # type: ignore[union-attr]
        self._kept = {part: None for part in parts}
        return states

    def _remove_stale_temporaries(self) -> None:
        """Temporary files of writers that died (the lock is held: none is in use)."""
        stale = list(self.path.parent.glob(f".{glob_escape(self.path.name)}.*.tmp"))
        parts = parts_dir(self.path)
        if parts.is_dir():
            stale += list(parts.glob(".part-*.tmp"))
        for path in stale:
            try:
                path.unlink()
            except OSError:
                pass

    # ---------------------------------------------------------------- writing
    def append(self, rows: list[EpisodeRow]) -> None:
        """Write ``rows`` as one new part file (complete on disk when this returns; never over another part).

        Raises:
            StorageError: The part could not be written (e.g. no space left); nothing partial is left.
        """
        if not rows:
            return
        directory = parts_dir(self.path)
        self._note_lost()  # before the folder is made again; named by consolidate (the campaign goes on)
        table = rows_to_table(rows, self._metadata)
        try:
            directory.mkdir(exist_ok=True)
            while True:
                target = directory / f"part-{self._next_part:06d}.parquet"
                self._next_part += 1
                try:
                    write_file(table, target, replace=False)
                    break
                except FileExistsError:
                    continue
        except OSError as err:
            raise StorageError(self._storage_message(err, directory, f"{len(rows)} finished row(s) could not be written")) from None
        self._kept[target] = len(rows)
        self.written_rows += len(rows)

    def _note_lost(self) -> None:
        """Note the part files of this campaign that were on disk and are gone (someone removed them or their folder)."""
        lost = [(part, rows) for part, rows in self._kept.items() if not part.is_file()]
        for part, rows in lost:
            del self._kept[part]
            self._lost[part] = rows
        if lost and not parts_dir(self.path).is_dir():
            self._folder_vanished = True

    def _lost_message(self) -> str:
        """One line on the rows lost with vanished part files, and what is on disk now (files that exist)."""
        rows = sum(r for r in self._lost.values() if r is not None)
        earlier = sum(1 for r in self._lost.values() if r is None)
        counted = f"{rows} finished row(s)" + (f" and the rows of {earlier} part file(s) of an earlier run" if earlier else "")
        gone = "the parts folder" if self._folder_vanished else f"{len(self._lost)} part file(s) in the parts folder"
        return (
            f"{gone} {str(parts_dir(self.path))!r} vanished while the campaign ran: {counted} in it are lost; "
            f"{self._on_disk()}; --resume runs the lost rows again"
        )

    def consolidate(self) -> int:
        """Merge the file and its parts into ``FILE.parquet`` (complete, then renamed over it) and remove the parts.

        Returns the row count.

        Raises:
            StorageError: The merged file could not be written (the file and its parts are as they were), or part
                files of this campaign vanished while it ran (the rest is merged, then the message counts the lost rows).
        """
        self._note_lost()
        if not _sources(self.path):
            if self._lost:
                raise StorageError(self._lost_message())
            return 0
        _, table = read_table(self.path)
        try:
            write_file(table.replace_schema_metadata(self._metadata), self.path, replace=True)
        except OSError as err:
            raise StorageError(self._storage_message(err, self.path, "the parts could not be merged into it")) from None
        shutil.rmtree(parts_dir(self.path), ignore_errors=True)
        self._kept = {}
        if self._lost:
            raise StorageError(self._lost_message())
        return table.num_rows

    def _on_disk(self) -> str:
        """Where the campaign's rows are now, naming only files that exist."""
        parts = _part_files(self.path)
        places = ([repr(self.shown)] if self.path.is_file() else []) + (
            [f"{len(parts)} part file(s) in {str(parts_dir(self.path))!r}"] if parts else []
        )
        if not places:
            return f"no row is on disk yet (there is no {self.shown!r} and no part file)"
        try:
            _, table = read_table(self.path)
            count = f"{table.num_rows} row(s)"
        except ConfigurationError:
            count = "the rows"
        alone = "" if self.path.is_file() else f" ({self.shown!r} itself is not written yet; reading it and --resume take the parts)"
        return f"{count} are on disk in {' and '.join(places)}{alone}"

    def _storage_message(self, err: OSError, where: Path, what: str) -> str:
        cause = err.strerror or str(err)
        hint = "free some space, then --resume continues" if err.errno == errno.ENOSPC else "fix it, then --resume continues"
        return f"cannot write {str(where)!r} ({cause}): {what}; {self._on_disk()} (nothing partial is left); {hint}"


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters escaped."""
    return re.sub(r"([*?\[])", r"[\1]", name)


# -------------------------------------------------------------------- files written whole
_AT_FDCWD, _AT_SYMLINK_FOLLOW = -100, 0x400
_libc = None


def _linkat(fd: int, target: Path) -> None:
    """Give the anonymous file ``fd`` the name ``target`` (``FileExistsError`` if it exists)."""
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(None, use_errno=True)
    source = f"/proc/self/fd/{fd}".encode()
    if _libc.linkat(_AT_FDCWD, source, _AT_FDCWD, os.fsencode(target), _AT_SYMLINK_FOLLOW) != 0:
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code), str(target))


def _anonymous_file(directory: Path) -> int | None:
    """An unnamed file in ``directory`` (``O_TMPFILE``, Linux), or ``None`` where the file system has none."""
    flag = getattr(os, "O_TMPFILE", None)
    if flag is None or not sys.platform.startswith("linux"):
        return None
    umask = os.umask(0)
    os.umask(umask)
    try:
        return os.open(directory, flag | os.O_WRONLY | getattr(os, "O_CLOEXEC", 0), 0o666 & ~umask)
    except OSError as err:
        if err.errno in (errno.EOPNOTSUPP, errno.EISDIR, errno.EINVAL, errno.ENOENT):
            return None  # no O_TMPFILE here: a named temporary instead
        raise


def _fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temporary_name(target: Path) -> Path:
    """The named temporary of ``target`` (where no anonymous file can be made)."""
    return target.with_name(f".{target.name}.{os.getpid()}.tmp")


def write_file(table: pa.Table, target: Path, *, replace: bool) -> None:
    """Write ``table`` as Parquet to ``target``, which appears only once complete (and synced).

    ``replace=False`` never overwrites: ``FileExistsError`` if ``target`` exists. A failure (a full
    disk, a kill) leaves ``target`` as it was and no temporary file (but for a kill on a file system
    without ``O_TMPFILE``, whose named temporary the next writer removes).
    """
    directory = target.parent
    fd = _anonymous_file(directory)
    if fd is not None:
        with os.fdopen(fd, "wb") as f:
            pq.write_table(table, f)
            f.flush()
            os.fsync(f.fileno())
            if replace:
                tmp = temporary_name(target)
                _linkat(f.fileno(), tmp)
                try:
                    os.replace(tmp, target)
                except BaseException:
                    tmp.unlink(missing_ok=True)
                    raise
            else:
                _linkat(f.fileno(), target)
        _fsync_directory(directory)
        return
    tmp = temporary_name(target)
    try:
        pq.write_table(table, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        if replace:
            os.replace(tmp, target)
        else:
            os.link(tmp, target)  # FileExistsError if a part of that name exists
            tmp.unlink()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(directory)
