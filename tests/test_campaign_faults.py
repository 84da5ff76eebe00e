"""Campaign results that nothing can lose or poison (issue 17): clashes, two writers, dying workers, kills, signals,
a full disk, bad sizes.

Every case runs a tiny point-mass campaign (4 episodes x 2 modes x 1 s) as a user would, injects its
fault, and compares the rows on disk column by column (all but the wall time) with one uninterrupted
reference run; it also checks that no process and no temporary file is left. The Ray variants that
start a Ray of their own run with ``ICLSAFE_RAY_FAULTS=1`` (each costs a Ray start-up); the SIGTERM
one and the wrong addresses always run.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import FULL_CAMPAIGNS, REPO
from iclsafe.campaign import EpisodeRow, ResultStore, read_results, read_table, summarize
from iclsafe.campaign.lock import lock_path
from iclsafe.campaign.row import NOT_REPRODUCED
from iclsafe.campaign.settings import CampaignSettings
from iclsafe.campaign.store import parts_dir
from iclsafe.command import main

psutil = pytest.importorskip("psutil")

TESTS = Path(__file__).resolve().parent
HAVE_RAY = importlib.util.find_spec("ray") is not None
RAY_FAULTS = HAVE_RAY and os.environ.get("ICLSAFE_RAY_FAULTS", "") not in ("", "0")
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="ray is not installed (pip install 'iclsafe[ray]')")
ray_faults = pytest.mark.skipif(not RAY_FAULTS, reason="a Ray of its own per case: ICLSAFE_RAY_FAULTS=1")

SETTINGS = ["--episodes", "4", "--seed", "7", "--modes", "icl", "robust", "--duration", "1", "--no-progress"]
SMALL = ["point_mass", *SETTINGS]
LOGGED = ["campaign_factories:logged_point_mass", *SETTINGS]
CRASHING = ["campaign_factories:crashing_point_mass", *SETTINGS]
UNITS = 8


def comparable(rows: list[EpisodeRow]) -> list[dict]:
    return [{k: v for k, v in r.to_dict().items() if k not in NOT_REPRODUCED} for r in rows]


def rows_of(path: Path) -> list[dict]:
    return comparable(read_results(path)[1])


@pytest.fixture(scope="module")
def reference_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small campaign, uninterrupted, on 2 workers (copy it; never change it)."""
    path = tmp_path_factory.mktemp("reference") / "reference.parquet"
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def reference(reference_file: Path) -> list[dict]:
    """The rows of the reference campaign."""
    rows = rows_of(reference_file)
    assert len(rows) == UNITS and all(r["status"] == "completed" for r in rows)
    return rows


def copy_of(reference_file: Path, target: Path) -> Path:
    shutil.copy(reference_file, target)
    return target


def leftovers(directory: Path) -> list[str]:
    """Temporary, partial, lock or parts files anywhere under ``directory``."""
    found = []
    for path in directory.rglob("*"):
        name = path.name
        if name.endswith((".tmp", ".partial", ".lock", ".probe")) or name.endswith(".parts") or ".tmp" in name:
            found.append(str(path.relative_to(directory)))
    return sorted(found)


def alive(pids: list[int]) -> list[str]:
    out = []
    for pid in pids:
        try:
            p = psutil.Process(pid)
            if p.status() != psutil.STATUS_ZOMBIE:
                out.append(f"{pid} {p.name()}")
        except psutil.NoSuchProcess:
            pass
    return out


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "iclsafe.command", *args]


def env() -> dict[str, str]:
    out = dict(os.environ)
    out["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), out.get("PYTHONPATH", "")])
    return out


def start(*args: str, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(command(*args), cwd=REPO, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)  # type: ignore[call-overload]


def wait_for(condition, timeout: float = 180.0, proc: subprocess.Popen | None = None) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the process ended early ({proc.returncode}): {proc.communicate()}")
        if time.monotonic() > deadline:
            raise AssertionError("timed out waiting")
        time.sleep(0.05)


def has_part(results: Path) -> bool:
    return parts_dir(results).is_dir() and any(parts_dir(results).glob("part-*.parquet"))


def one_line(err: str, prefix: str = "iclsafe campaign: error:") -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(prefix) and "Traceback" not in err, err
    return lines[0]


def descendants(pid: int) -> list[int]:
    return [c.pid for c in psutil.Process(pid).children(recursive=True)]


def lock_held(results: Path, pid: int) -> bool:
    try:
        return json.loads(lock_path(results).read_text()).get("pid") == pid
    except (OSError, ValueError):
        return False


def pool_started(pid: int) -> bool:
    """The campaign ``pid`` has started its pool (a spawned worker), so it has passed its checks and holds the lock."""
    for child in psutil.Process(pid).children():
        try:
            if "multiprocessing" in " ".join(child.cmdline()):
                return True
        except psutil.Error:
            pass
    return False


# ------------------------------------------------------------------------------------------ clashes
def test_outputs_that_clash_are_refused_in_one_line_and_nothing_is_touched(
    reference: list[dict], reference_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    results = copy_of(reference_file, tmp_path / "r.parquet")
    before = results.read_bytes()
    link = tmp_path / "link.json"
    link.symlink_to(results)
    capsys.readouterr()
    cases = [
        (["--summary", str(results)], "the summary"),
        (["--summary", str(link)], "are the same path"),
        (["--summary", str(parts_dir(results) / "s.json")], "one holds the other"),
        (["--summary", str(lock_path(results))], "the summary"),
        (["--plots", str(parts_dir(results))], "parts folder"),
        (["--summary", str(tmp_path / "s.json"), "--plots", str(tmp_path / "s.json")], "plots folder"),
    ]
    for extra, needle in cases:
        status = main(["campaign", *SMALL, "--results", str(results), "--resume", *extra])
        line = one_line(capsys.readouterr().err)
        assert status == 2 and needle in line, (extra, line)
    other = tmp_path / "other.parquet"
    shutil.copy(results, other)
    assert main(["campaign", *SMALL, "--results", str(tmp_path / "new.parquet"), "--summary", str(other)]) == 2
    assert "is an existing Parquet file" in one_line(capsys.readouterr().err)
    assert results.read_bytes() == before and other.read_bytes() == before and not (tmp_path / "new.parquet").exists()
    assert rows_of(results) == reference and leftovers(tmp_path) == []


def test_replay_recording_that_clashes_with_the_results_is_refused(
    reference: list[dict], reference_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    results = copy_of(reference_file, tmp_path / "r.parquet")
    before = results.read_bytes()
    link = tmp_path / "link.rrd"
    link.symlink_to(results)
    capsys.readouterr()
    for rrd, needle in [(results, "would overwrite the results file"), (link, "would overwrite the results file"),
                        (parts_dir(results) / "x.rrd", "parts folder"), (lock_path(results), "lock file")]:
        status = main(["replay", str(results), "--episode", "1", "--mode", "icl", "--rrd", str(rrd)])
        line = one_line(capsys.readouterr().err, "iclsafe replay: error:")
        assert status == 2 and needle in line, line
    assert results.read_bytes() == before and link.is_symlink() and rows_of(results) == reference


def test_a_symlinked_results_file_is_followed_and_resumed_and_workers_are_capped(
    reference: list[dict], reference_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """The results and the summary are symlinks: the rows go to their targets, the links stay links."""
    settings, rows = read_results(reference_file)
    target_dir = tmp_path / "real"
    target_dir.mkdir()
    target = target_dir / "r.parquet"
    store = ResultStore(target, settings)  # half the campaign, as a killed run leaves it (in parts)
    store.open(resume=False)
    store.append(rows[:3])
    store.close()
    link, summary_target = tmp_path / "link.parquet", target_dir / "s.json"
    link.symlink_to(target)
    summary_link = tmp_path / "s.json"
    summary_link.symlink_to(summary_target)
    capsys.readouterr()
    assert main(["campaign", *SMALL, "--results", str(link), "--resume", "--workers", "1000", "--summary", str(summary_link)]) == 0
    out = capsys.readouterr()
    assert link.is_symlink() and summary_link.is_symlink() and target.is_file() and summary_target.is_file()
    assert rows_of(link) == rows_of(target) == reference
    if os.cpu_count() and os.cpu_count() < 1000:  # type: ignore[operator]
        assert "note: --workers 1000 is more than the" in out.err and "using" in out.err
    assert json.loads(summary_target.read_text())["rows"] == UNITS
    assert leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------ one writer
def test_a_second_campaign_on_the_same_path_refuses_at_once_and_touches_nothing(
    reference: list[dict], tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    results = tmp_path / "r.parquet"
    first = start("campaign", *SMALL, "--workers", "2", "--results", str(results))
    wait_for(lambda: lock_held(results, first.pid) and pool_started(first.pid), proc=first)
    capsys.readouterr()
    for seed in ("7", "8"):  # the same settings, and another seed
        args = [a if a != "7" else seed for a in SMALL]
        assert main(["campaign", *args, "--workers", "2", "--results", str(results), "--resume"]) == 2
        line = one_line(capsys.readouterr().err)
        assert f"is being written by another campaign (pid {first.pid} on host" in line, line
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert rows_of(results) == reference and leftovers(tmp_path) == []


def test_a_stale_lock_is_taken_over(
    reference: list[dict], reference_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    results = copy_of(reference_file, tmp_path / "r.parquet")
    lock_path(results).write_text(json.dumps({"pid": 999999, "host": socket.gethostname(), "started": 0}))
    assert main(["campaign", *SMALL, "--results", str(results), "--resume"]) == 0
    assert "took over the stale lock of pid 999999" in capsys.readouterr().err
    assert rows_of(results) == reference and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------ dying workers
@pytest.fixture
def importable_factories(monkeypatch: pytest.MonkeyPatch) -> None:
    """Ray's workers import ``campaign_factories`` through PYTHONPATH (the pool's get the driver's sys.path)."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))


@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=ray_faults)])
def test_one_crashing_unit_costs_only_itself(
    reference: list[dict], tmp_path: Path, capsys: pytest.CaptureFixture[str], engine: str, importable_factories: None,
) -> None:
    results = tmp_path / "r.parquet"
    assert main(["campaign", *CRASHING, "--workers", "2", "--engine", engine, "--results", str(results)]) == 0
    rows = rows_of(results)
    crashed = [r for r in rows if (r["episode"], r["mode"]) == (1, "icl")]
    assert len(rows) == UNITS and crashed[0]["status"] == "error"
    assert "died 3 times" in crashed[0]["error"] or "failed 3 times" in crashed[0]["error"]
    assert [r for r in rows if r is not crashed[0]] == [r for r in reference if (r["episode"], r["mode"]) != (1, "icl")]
    out = capsys.readouterr().out
    assert "episode 1 icl: error:" in out  # named under the table
    # Replaying the error row runs it again in a fresh process (which dies again): reported, not compared.
    assert main(["replay", str(results), "--episode", "1", "--mode", "icl", "--scenario", CRASHING[0]]) == 0
    assert "reproduced: the unit fails again" in capsys.readouterr().out
    assert leftovers(tmp_path) == []


def test_resume_reruns_error_rows_unless_told_not_to_and_replay_reports_the_rerun(
    reference: list[dict], reference_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    results = copy_of(reference_file, tmp_path / "r.parquet")
    settings, _ = read_results(results)
    poisoned = EpisodeRow.failed(2, "robust", 7, (2,), "the worker process died 3 times (a flaky machine)")
    store = ResultStore(results, settings)
    store.open(resume=True)
    store.append([poisoned])
    store.consolidate()
    store.close()
    capsys.readouterr()
    assert main(["replay", str(results), "--episode", "2", "--mode", "robust"]) == 1
    captured = capsys.readouterr()
    assert "the row is an error row" in captured.out and "the error did not reproduce" in captured.err
    assert main(["campaign", *SMALL, "--results", str(results), "--resume", "--no-retry-errors"]) == 0
    assert [r["status"] for r in rows_of(results)].count("error") == 1
    assert main(["campaign", *SMALL, "--results", str(results), "--resume"]) == 0
    assert "running the 1 error row(s)" in capsys.readouterr().err
    assert rows_of(results) == reference and leftovers(tmp_path) == []


def _kill_three_workers(log: Path, done: threading.Event, killed: list[tuple[int, str]]) -> None:
    """Kill the worker of each of the first three units seen starting (each unit at most once)."""
    seen: set[tuple[int, str]] = set()
    while len(killed) < 3 and not done.is_set():
        lines = log.read_text().splitlines() if log.exists() else []
        for line in lines:
            pid, episode, mode = line.split()
            unit = (int(episode), mode)
            if unit in seen or len(killed) >= 3 or int(pid) == os.getpid():  # (a probe built in the driver itself)
                continue
            seen.add(unit)
            try:
                os.kill(int(pid), signal.SIGKILL)
                killed.append(unit)
            except ProcessLookupError:
                pass
        time.sleep(0.02)


@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=ray_faults)])
def test_a_worker_killed_three_times_costs_no_row(
    reference: list[dict], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, engine: str, importable_factories: None,
) -> None:
    log = tmp_path / "units.log"
    monkeypatch.setenv("ICLSAFE_TEST_UNIT_LOG", str(log))
    results = tmp_path / "r.parquet"
    done, killed = threading.Event(), []  # type: ignore[var-annotated]
    killer = threading.Thread(target=_kill_three_workers, args=(log, done, killed))
    killer.start()
    try:
        assert main(["campaign", *LOGGED, "--workers", "2", "--engine", engine, "--results", str(results)]) == 0
    finally:
        done.set()
        killer.join()
    assert len(killed) == 3
    assert rows_of(results) == reference  # every unit, none an error
    assert leftovers(tmp_path) == ["units.log"] or leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------ kills and signals
@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=ray_faults)])
def test_sigkill_of_the_driver_leaves_no_process_and_resume_completes(
    reference: list[dict], tmp_path: Path, capsys: pytest.CaptureFixture[str], engine: str,
) -> None:
    results = tmp_path / "r.parquet"
    proc = start("campaign", *SMALL, "--workers", "2", "--engine", engine, "--results", str(results), start_new_session=True)
    wait_for(lambda: has_part(results), proc=proc)
    children = descendants(proc.pid)
    assert children
    proc.kill()
    proc.communicate(timeout=30)
    time.sleep(5)
    assert alive(children) == [], "processes outlived the driver"
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(results), "--resume"]) == 0
    assert "took over the stale lock" in capsys.readouterr().err
    assert rows_of(results) == reference and leftovers(tmp_path) == []


@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=ray_faults)])
def test_sigterm_before_the_first_row_then_resume_starts_the_campaign(reference: list[dict], tmp_path: Path, engine: str) -> None:
    results = tmp_path / "r.parquet"
    proc = start("campaign", *SMALL, "--workers", "2", "--engine", engine, "--results", str(results))
    # The lock is held (the file is open for writing) and the pool is starting: set up, no row yet.
    if engine == "local":
        wait_for(lambda: lock_held(results, proc.pid) and pool_started(proc.pid), proc=proc)
    else:  # Ray is up before the lock is taken (a first, momentary look at the lock comes before the checks)
        wait_for(lambda: lock_held(results, proc.pid), proc=proc)
        time.sleep(0.3)
        assert lock_held(results, proc.pid)
    assert not has_part(results)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "--resume continues" in err and "Traceback" not in err
    assert not results.exists() and not has_part(results) and leftovers(tmp_path) == []
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(results), "--resume"]) == 0
    assert rows_of(results) == reference and leftovers(tmp_path) == []


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_command_starts_is_one_line(tmp_path: Path, signum: int, status: int) -> None:
    """In the first second (imports, kernel loading) of `iclsafe run` and `iclsafe campaign`: no traceback."""
    for args, prefix in [(["run", "point_mass", "--duration", "1", "--summary", str(tmp_path / "s.json")], "iclsafe run point_mass:"),
                         (["campaign", *SMALL, "--results", str(tmp_path / "r.parquet")], "iclsafe campaign:")]:
        proc = start(*args)
        time.sleep(0.5)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        lines = [line for line in err.splitlines() if line.strip()]
        assert proc.returncode == status and len(lines) == 1 and lines[0].startswith(prefix), err
        assert "interrupted by" in lines[0] and "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == []


def _ray_processes_of(pid: int) -> list[int]:
    return descendants(pid)


@needs_ray
@pytest.mark.parametrize(("signum", "status", "group"), [
    (signal.SIGTERM, 143, False),
    pytest.param(signal.SIGINT, 130, True, marks=ray_faults),  # a Ctrl-C: the whole process group
])
def test_a_signal_with_ray_reports_like_local(
    reference: list[dict], tmp_path: Path, signum: int, status: int, group: bool,
) -> None:
    results, summary = tmp_path / "r.parquet", tmp_path / "s.json"
    proc = start("campaign", *SMALL, "--workers", "2", "--engine", "ray", "--results", str(results), "--summary", str(summary),
                 start_new_session=True)
    wait_for(lambda: has_part(results), proc=proc)
    children = descendants(proc.pid)
    if group:
        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    assert "episodes with h > 0" in out and f"summary written to {summary}" in out
    assert json.loads(summary.read_text())["interrupted"] == signal.Signals(signum).name
    assert "--resume continues" in err and "Traceback" not in err
    time.sleep(2)
    assert alive(children) == []
    partial = rows_of(results)
    assert 0 < len(partial) < UNITS and partial == [r for r in reference if r in partial]
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(results), "--resume"]) == 0
    assert rows_of(results) == reference and leftovers(tmp_path) == []


@needs_ray
def test_a_wrong_ray_address_is_one_line(tmp_path: Path) -> None:
    """Nothing listening (refused), and a port that accepts but never answers (Ray would wait for minutes). The refused
    address is found before the scenario check, whose first compile of the kernels takes minutes with an empty cache."""
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)
    closed = socket.socket()
    closed.bind(("127.0.0.1", 0))
    free_port = closed.getsockname()[1]
    closed.close()
    cases = [f"127.0.0.1:{free_port}"] + ([f"127.0.0.1:{silent.getsockname()[1]}"] if RAY_FAULTS else [])
    try:
        for address in cases:
            results = tmp_path / "r.parquet"
            proc = start("campaign", *SMALL, "--engine", "ray", "--address", address, "--results", str(results))
            _, err = proc.communicate(timeout=30)  # the acceptance's bound: one line within 30 s
            assert proc.returncode == 2 and address in one_line(err), err
            assert not results.exists() and leftovers(tmp_path) == []
    finally:
        silent.close()


# ------------------------------------------------------------------------------------------ consolidation
KILL_WHILE_MERGING = r"""
import os, sys, time
import pyarrow.parquet as pq
from iclsafe.campaign import ResultStore, read_results
real = pq.write_table
def slow(table, where, **kw):
    real(table.slice(0, 1), where, **kw)   # a part of the file is written ...
    print("writing", flush=True)
    time.sleep(60)                          # ... and the process is killed here
pq.write_table = slow
settings, _ = read_results(sys.argv[1])
store = ResultStore(sys.argv[1], settings)
store.open(resume=True)
store.consolidate()
"""


def test_a_kill_during_consolidation_leaves_no_temporary_file(reference: list[dict], reference_file: Path, tmp_path: Path) -> None:
    results = tmp_path / "r.parquet"
    settings, rows = read_results(reference_file)
    store = ResultStore(results, settings)  # the state a kill mid-campaign leaves: parts only
    store.open(resume=False)
    store.append(rows[:5])
    store.close()
    before = sorted(p.name for p in parts_dir(results).iterdir())
    proc = subprocess.Popen([sys.executable, "-c", KILL_WHILE_MERGING, str(results)], cwd=REPO, env=env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    proc.kill()
    proc.communicate(timeout=30)
    assert sorted(p.name for p in parts_dir(results).iterdir()) == before and not results.exists()
    assert [p for p in leftovers(tmp_path) if ".tmp" in p] == []
    assert main(["campaign", *SMALL, "--results", str(results), "--resume"]) == 0
    assert rows_of(results) == reference and leftovers(tmp_path) == []


SIGNAL_WHILE_MERGING = r"""
import sys, time
import pyarrow.parquet as pq
from iclsafe.campaign.store import ResultStore
from iclsafe.command import main
real_write, real_consolidate, merging = pq.write_table, ResultStore.consolidate, []
def consolidate(self):
    merging.append(True)
    return real_consolidate(self)
def write_table(table, where, **kw):
    if merging:
        print("merging", file=sys.stderr, flush=True)
        time.sleep(3)                      # SIGTERM arrives here
    return real_write(table, where, **kw)
ResultStore.consolidate, pq.write_table = consolidate, write_table
sys.exit(main(sys.argv[1:]))
"""


def test_a_signal_during_consolidation_waits_for_the_merged_file(reference: list[dict], reference_file: Path, tmp_path: Path) -> None:
    results = tmp_path / "r.parquet"
    settings, rows = read_results(reference_file)
    store = ResultStore(results, settings)  # parts of 5 rows: the resumed campaign runs 3 units, then merges
    store.open(resume=False)
    store.append(rows[:5])
    store.close()
    proc = subprocess.Popen([sys.executable, "-c", SIGNAL_WHILE_MERGING, "campaign", *SMALL, "--workers", "2", "--results",
                             str(results), "--resume"], cwd=REPO, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    for line in proc.stderr:
        if line.strip() == "merging":
            break
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert f"interrupted by SIGTERM; {UNITS} of {UNITS} rows are in" in err and "Traceback" not in err
    assert rows_of(results) == reference and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------------------ a full disk
@pytest.fixture
def small_disk(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A 2 MB tmpfs (skipped where it cannot be mounted, e.g. not root)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({done.stderr.strip() or done.returncode}); run as root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def fill(directory: Path) -> Path:
    """Fill the file system of ``directory`` to the last byte; returns the filler file."""
    filler = directory / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    return filler


@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=ray_faults)])
def test_a_full_disk_mid_campaign_keeps_every_row_on_disk_and_resume_continues(
    reference: list[dict], small_disk: Path, capsys: pytest.CaptureFixture[str], engine: str,
) -> None:
    results = small_disk / "r.parquet"
    filled: list[Path] = []

    def fill_after_the_first_part() -> None:
        deadline = time.monotonic() + 180
        while not has_part(results) and time.monotonic() < deadline:
            time.sleep(0.01)
        filled.append(fill(small_disk))

    filler = threading.Thread(target=fill_after_the_first_part)
    filler.start()
    status = main(["campaign", *SMALL, "--workers", "1", "--engine", engine, "--results", str(results), "--summary", str(small_disk / "s.json")])
    filler.join()
    line = one_line(capsys.readouterr().err)
    assert status == 2 and "No space left on device" in line and "--resume continues" in line, line
    kept = rows_of(results)
    assert 0 < len(kept) < UNITS and kept == [r for r in reference if r in kept]  # every row on disk is whole and right
    assert [p for p in leftovers(small_disk) if not p.endswith(".parts")] == [] and not (small_disk / "s.json").exists()
    filled[0].unlink()
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(results), "--resume"]) == 0
    assert rows_of(results) == reference and leftovers(small_disk) == []


def test_a_full_disk_during_a_recorded_run_is_one_line_and_leaves_no_partial_file(small_disk: Path, tmp_path: Path) -> None:
    rrd, summary = small_disk / "run.rrd", tmp_path / "s.json"
    proc = start("run", "point_mass", "--duration", "2", "--rrd", str(rrd), "--summary", str(summary))
    wait_for(lambda: (small_disk / ".run.rrd.partial").exists(), proc=proc)
    fill(small_disk)
    _, err = proc.communicate(timeout=120)
    line = one_line(err, "iclsafe run point_mass: error:")
    assert proc.returncode == 2 and "the recording" in line and "could not be written" in line, err
    assert sorted(p.name for p in small_disk.iterdir()) == ["filler"]
    data = json.loads(summary.read_text())  # the summary (on another disk) keeps every step that ran
    assert data["status"] == "stopped" and data["steps"] > 0


# ------------------------------------------------------------------------------------------ bad sizes
@pytest.mark.parametrize(("args", "needle"), [
    (["--episodes", "4", "--duration", "1e12"], "--duration 1e+12 s (1000000000000000 steps) needs about"),
    (["--episodes", "1000000000", "--duration", "1"], "--episodes 1000000000 (2000000000 runs) needs about"),
])
def test_sizes_that_cannot_fit_are_refused_up_front(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str,
) -> None:
    results = tmp_path / "r.parquet"
    status = main(["campaign", "point_mass", "--seed", "7", "--modes", "icl", "robust", *args, "--no-progress", "--results", str(results)])
    line = one_line(capsys.readouterr().err)
    assert status == 2 and needle in line and "more than 75% of the" in line, line
    assert os.listdir(tmp_path) == []


def test_the_driver_keeps_a_few_bytes_per_pending_unit() -> None:
    """10^6 units: the driver's bookkeeping while it runs (the states and the lazy pending units) is a few MB
    (it was ~2.4 kB per unit as a list of units); the whole driver is measured by benchmarks/campaign_memory.py."""
    import tracemalloc

    from iclsafe.campaign.units import UnitStates

    settings = CampaignSettings("point_mass", 1_000_000, modes=("icl",))
    tracemalloc.start()
    states = UnitStates(settings)
    pending = states.pending()
    it = iter(pending)
    first = [next(it) for _ in range(10)]
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(pending) == 1_000_000 and first[0] == (0, "icl") and first[-1] == (9, "icl")
    assert peak < 8 * 2**20, peak


DRIVER_IMPORTS = r"""
import sys
import iclsafe.command as command
command.build_parser()
from iclsafe.campaign import CampaignSettings, LocalEngine, ResultStore, summarize, run_campaign, read_table
from iclsafe.campaign.preflight import check_scenario
heavy = [m for m in ("iclsafe.scenarios", "iclsafe.simulation", "iclsafe.filter", "numba", "mujoco", "rerun") if m in sys.modules]
print(heavy)
"""


def test_the_campaign_driver_does_not_load_the_simulation_stack() -> None:
    """What keeps the driver small (benchmarks/campaign_memory.py: ~120 MiB for 10^6 units, against ~300 with the stack)."""
    out = subprocess.run([sys.executable, "-c", DRIVER_IMPORTS], cwd=REPO, env=env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------------------------------ the report
def _row(episode: int, mode: str, **changes: object) -> EpisodeRow:
    base = EpisodeRow.failed(episode, mode, 7, (episode,), "x")
    values = {**base.to_dict(), "status": "completed", "error": None, "steps": 1000, "max_barrier": -0.1, "L": -0.1,
              "barrier_violation_steps": 0, "infeasible_steps": 0, "bound_violation_steps": 0, "fault_steps": 0,
              "certificate_resets": 0, **changes}
    return EpisodeRow.from_dict(values)


def test_the_report_names_every_run_to_look_at_and_keeps_stopped_runs_out_of_the_headline() -> None:
    settings = CampaignSettings("paper_example", 3, seed=7, modes=("icl", "robust"), duration=10.0)
    rows = [
        _row(0, "icl", L=-0.02), _row(0, "robust", L=-0.7),
        _row(1, "icl", L=-0.03, infeasible_steps=3, first_infeasible_step=0, first_infeasible_time=0.0, infeasible_barriers=("B2",)),
        _row(1, "robust", L=-0.9, barrier_violation_steps=5, first_violation_step=40, first_violation_time=0.04,
             violation_barriers=("B1", "B3"), max_barrier=0.01),
        _row(2, "icl", L=-0.025),
        _row(2, "robust", status="stopped", error="FaultError: non-finite state x=[1e156, 1e163]", steps=21, L=9.1e81,
             max_barrier=9.1e81, stopped_at_step=21, stopped_at_time=0.021, first_fault_step=21, first_fault_time=0.021,
             first_fault_cause="non-finite state x=[1e156, 1e163]", barrier_violation_steps=17, first_violation_step=4,
             first_violation_time=0.004, violation_barriers=("B1", "B2", "B3")),
    ]
    report = summarize(settings, rows)
    robust = report.modes["robust"]
    assert robust.worst_L == -0.7 and robust.median_L == -0.8 and robust.stopped_worst_L == 9.1e81  # 9.1e81 kept apart
    assert (robust.stopped, robust.failed, robust.errors, robust.fault_episodes, robust.fault_steps) == (1, 0, 1, 1, 0)
    assert report.ratio_episodes["robust_over_icl"] == 2  # the stopped run is in no ratio
    assert [(r["episode"], r["mode"]) for r in report.look_at] == [(1, "icl"), (1, "robust"), (2, "robust")]
    text = report.table().splitlines()
    lines = text[text.index(next(t for t in text if t.startswith("runs to look at"))) + 1:]
    assert lines[0] == "  episode 1 icl: completed; infeasible on 3 step(s) from t=0 s (step 0), rows B2; max h -0.1, L -0.03"
    assert lines[1] == "  episode 1 robust: completed; h > 0 on 5 step(s) from t=0.04 s (step 40), rows B1, B3; max h 0.01, L -0.9"
    assert lines[2].startswith("  episode 2 robust: stopped at t=0.021 s (step 21): FaultError: non-finite state")
    assert "h > 0 on 17 step(s) from t=0.004 s (step 4), rows B1, B2, B3" in lines[2]
    assert "first fault at t=0.021 s (step 21) (0 fault steps counted): the one that stopped it" in lines[2]
    assert lines[2].endswith("L 9.1e+81 [stopped: not in the headline]")
    assert report.failures == [{"episode": 2, "mode": "robust", "status": "stopped", "seed_entropy": 7, "seed_spawn_key": [2],
                                "error": "FaultError: non-finite state x=[1e156, 1e163]"}]


@pytest.mark.skipif(not FULL_CAMPAIGNS, reason="20 episodes x 3 modes x 10 s per scenario: ICLSAFE_FULL_CAMPAIGNS=1")
@pytest.mark.parametrize("engine", ["local", pytest.param("ray", marks=needs_ray)])
@pytest.mark.parametrize("scenario", ["paper_example", "two_link_arm"])
def test_acceptance_report_of_a_campaign_with_stopped_and_infeasible_runs(scenario: str, engine: str, tmp_path: Path) -> None:
    """The issue's acceptance campaign: every run with h > 0, infeasible steps or a fault is named with its first
    time and step, its rows and the reason; the headline worst L is over completed runs only."""
    results = REPO / "out" / f"issue17_{scenario}_{engine}.parquet"
    args = ["campaign", scenario, "--episodes", "20", "--seed", "7", "--duration", "10", "--engine", engine, "--workers", "2",
            "--results", str(results), "--summary", str(results.with_suffix(".json")), "--no-progress"]
    if results.exists() or parts_dir(results).exists():
        args.append("--resume")
    assert main(args) == 0
    settings, table = read_table(results)
    report = summarize(settings, table)
    print(report.table(listed=1000))
    rows = read_results(results)[1]
    flagged = {(r.episode, r.mode) for r in rows if r.status != "completed" or r.barrier_violation_steps or r.infeasible_steps
               or r.fault_steps or r.first_fault_step is not None}
    assert {(r["episode"], r["mode"]) for r in report.look_at} == flagged
    for r in report.look_at:
        line = next(t for t in report.table(listed=1000).splitlines() if t.startswith(f"  episode {r['episode']} {r['mode']}:"))
        if r["violation_steps"]:
            assert f"(step {r['first_violation_step']}), rows " in line
        if r["infeasible_steps"]:
            assert f"(step {r['first_infeasible_step']}), rows " in line
        if r["status"] == "stopped":
            assert f"stopped at t={r['stopped_at_time']:.4g} s (step {r['stopped_at_step']}): " in line
    for mode, stats in report.modes.items():
        completed = [r.L for r in rows if r.mode == mode and r.status == "completed" and r.L is not None]
        assert stats.worst_L == (max(completed) if completed else None)



def test_the_campaign_knows_every_filter_mode() -> None:
    """settings.MODES mirrors iclsafe.filter.Mode (not imported there, to keep the driver light)."""
    from iclsafe.campaign.settings import MODES
    from iclsafe.command import MODES as COMMAND_MODES
    from iclsafe.filter import Mode

    assert sorted(MODES) == sorted(COMMAND_MODES) == sorted(m.value for m in Mode)


def test_workers_started_early_run_the_units_and_end_at_once_when_not_taken() -> None:
    """LocalEngine.prepare starts the workers while the caller checks the scenario: the next run takes them (no other
    worker is started), and close() ends those no run took."""
    from iclsafe.campaign import LocalEngine

    def gone(pid: int) -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        return False

    settings = CampaignSettings("point_mass", 1, seed=0, modes=("icl",), duration=0.05)
    engine = LocalEngine(workers=1)
    engine.prepare(settings)
    early = engine._early[0]
    rows = [row for row in engine.run(settings, [(0, "icl")], lambda: False) if row is not None]
    assert [(r.episode, r.mode, r.status, r.steps) for r in rows] == [(0, "icl", "completed", 50)]
    assert engine._early == [] and early.ran == 1  # the run took it (and ended it with the run)

    engine.prepare(settings)
    pid = engine._early[0].process.pid
    assert pid is not None and not gone(pid)
    engine.close()
    assert engine._early == [] and gone(pid)
