"""Files, flags and disks that cannot be turned against the user (issue 28): a results file does not choose the code
replay runs, the size rules are the same for run, check, campaign and replay, a flag given twice is refused (or
repeats by design), a full disk or a lost folder is one line naming files that exist, and the scenario check has a
time limit and tells a memory limit from a fault of the scenario."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from conftest import REPO
from iclsafe.campaign import EpisodeRow, ResultStore, read_results
from iclsafe.campaign.settings import CampaignSettings
from iclsafe.campaign.store import METADATA_KEY, parts_dir
from iclsafe.command import main

TESTS = Path(__file__).resolve().parent
TINY = ["--episodes", "2", "--seed", "3", "--modes", "icl", "--duration", "0.01", "--no-progress", "--workers", "1"]


def env() -> dict[str, str]:
    out = dict(os.environ)
    out["PYTHONPATH"] = os.pathsep.join([str(TESTS), str(REPO), out.get("PYTHONPATH", "")])
    return out


def command(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "iclsafe.command", *args], cwd=REPO, env=env(), capture_output=True, text=True, timeout=timeout)


def one_line(err: str, prefix: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(prefix) and "Traceback" not in err, err
    return lines[0]


def listing(directory: Path) -> list[str]:
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*"))


@pytest.fixture(scope="module")
def tiny_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished campaign of two 10-step point-mass runs."""
    path = tmp_path_factory.mktemp("tiny") / "tiny.parquet"
    assert main(["campaign", "point_mass", *TINY, "--results", str(path)]) == 0
    return path


def forged(source: Path, target: Path, **changes: object) -> Path:
    """A copy of ``source`` whose campaign metadata has ``changes`` (a file someone edited or sent)."""
    table = pq.read_table(source)
    meta = dict(table.schema.metadata)
    data = {**json.loads(meta[METADATA_KEY]), **changes}
    meta[METADATA_KEY] = json.dumps(data).encode()
    pq.write_table(table.replace_schema_metadata(meta), target)
    return target


def error_row_file(path: Path, settings: CampaignSettings) -> Path:
    """A results file of ``settings`` with one error row for episode 0 (written without running anything)."""
    with ResultStore(path, settings) as store:
        store.open(resume=False)
        store.append([EpisodeRow.failed(0, settings.modes[0], settings.seed, (0,), "x")])
        store.consolidate()
    return path


# ------------------------------------------------------------------------------------------ replay imports only what you name
@pytest.mark.parametrize("scenario", ["os:abort", "this:x"])
def test_replay_does_not_import_a_factory_the_file_names(tiny_results: Path, tmp_path: Path, scenario: str) -> None:
    """Before: os:abort ended replay with exit -6, this:x printed the Zen of Python; now one line says how to allow it."""
    results = forged(tiny_results, tmp_path / "sent.parquet", scenario=scenario)
    before = listing(tmp_path)
    out = command("replay", str(results), "--episode", "0", "--mode", "icl")
    line = one_line(out.stderr, "iclsafe replay: error:")
    assert out.returncode == 2, out
    assert f"made with the scenario {scenario!r}, a module:factory" in line and f"--scenario {scenario}" in line
    assert out.stdout == "" and listing(tmp_path) == before


def test_replay_refuses_a_factory_other_than_the_one_named(tiny_results: Path, tmp_path: Path) -> None:
    results = forged(tiny_results, tmp_path / "sent.parquet", scenario="os:abort")
    out = command("replay", str(results), "--episode", "0", "--mode", "icl", "--scenario", "campaign_factories:logged_point_mass")
    line = one_line(out.stderr, "iclsafe replay: error:")
    assert out.returncode == 2 and "is not the scenario of" in line and "--scenario os:abort" in line, out


def test_the_command_knows_the_built_in_scenarios_and_the_check_timeout() -> None:
    """One registry: the campaign's randomizers and the commands' entries are the scenarios of ``NAMES``, each
    named as registered; the light copy of the check timeout the driver uses agrees with the real one."""
    from iclsafe import command
    from iclsafe.campaign.preflight import CHECK_TIMEOUT
    from iclsafe.campaign.registry import BUILT_IN
    from iclsafe.ready_made import NAMES, ready_made

    assert tuple(BUILT_IN) == NAMES == tuple(ready_made())
    assert [BUILT_IN[name]().name for name in NAMES] == list(NAMES)
    assert [ready_made()[name].name for name in NAMES] == list(NAMES)
    assert command.CHECK_TIMEOUT == CHECK_TIMEOUT


def test_a_command_does_not_import_mujocos_rendering() -> None:
    """``iclsafe run NAME``'s set-up: MuJoCo told not to load GLFW (unless the environment says otherwise), the
    scenario's entry found by its name, and an unknown name refused with the valid ones."""
    probe = (
        "import os, sys\n"
        "from iclsafe.ready_made import entry, no_rendering\n"
        "no_rendering(); import mujoco\n"
        "spec = entry('two_link_arm')\n"
        "print(os.environ.get('MUJOCO_GL'), 'glfw' in sys.modules, spec.name)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["disable", "False", "two_link_arm"]
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env={**env, "MUJOCO_GL": "egl"}, check=True)
    assert out.stdout.split()[0] == "egl"  # (the user's choice is kept)
    from iclsafe.ready_made import entry

    with pytest.raises(KeyError, match="no ready-made scenario 'nope' \\(ready-made: point_mass, two_link_arm"):
        entry("nope")


# ------------------------------------------------------------------------------------------ the same size rules
@pytest.mark.parametrize("which", ["run", "check", "campaign", "replay"])
def test_a_duration_that_cannot_fit_is_refused_up_front_by_every_command(
    which: str, tiny_results: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: check --duration 1e12 ended in a traceback (_ArrayMemoryError: Unable to allocate 7.11 PiB)."""
    work = tmp_path / "work"
    work.mkdir()
    if which == "replay":
        results = forged(tiny_results, work / "long.parquet", duration=1e12)
        argv = ["replay", str(results), "--episode", "0", "--mode", "icl", "--rrd", str(work / "r.rrd")]
    elif which == "campaign":
        argv = ["campaign", "point_mass", "--episodes", "1", "--duration", "1e12", "--no-progress", "--results", str(work / "r.parquet")]
    else:
        argv = [which, "point_mass", "--duration", "1e12", "--summary", str(work / "s.json")] if which == "run" else [which, "point_mass", "--duration", "1e12"]
    before = listing(work)
    status = main(argv)
    line = one_line(capsys.readouterr().err, "iclsafe")
    assert status == 2 and "1e+12 s (1000000000000000 steps) needs about" in line and "more than 75% of the" in line, line
    assert listing(work) == before


# ------------------------------------------------------------------------------------------ flags given twice
@pytest.mark.parametrize("argv", [
    ["run", "point_mass", "--duration", "1", "--duration", "0.5"],
    ["run", "point_mass", "--compare", "--compare"],
    ["check", "point_mass", "--mode", "icl", "--mode", "robust"],
    ["campaign", "point_mass", "--episodes", "1", "--episodes", "2", "--results", "never.parquet"],
    ["replay", "never.parquet", "--episode", "0", "--episode", "1", "--mode", "icl"],
])
def test_a_flag_given_twice_is_refused_in_one_line(
    argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: the last value won silently (--duration 1 --duration 0.5 ran 0.5 s)."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    line = one_line(capsys.readouterr().err, "iclsafe")
    flag = next(a for a in argv if a.startswith("--") and argv.count(a) == 2)
    assert exit_.value.code == 2 and f"{flag} is given twice" in line and "give it once" in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_every_payload_change_applies(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: two --payload-change flags ran only the second."""
    summary = tmp_path / "s.json"
    status = main([
        "run", "payload", "--duration", "0.4", "--payload-change", "0.1:2.5@0.02,0.04,0.13",
        "--payload-change", "0.2:0.5@0.0,0.0,0.1", "--summary", str(summary),
    ])
    assert status == 0, capsys.readouterr().err
    changes = json.loads(summary.read_text())["truth_changes"]
    masses = [(c["step"], c["name"]) for c in changes if c["name"] == "link7.m"]
    assert masses == [(50, "link7.m"), (100, "link7.m")] and len(changes) == 20
    first, second = (c["value"] for c in changes if c["name"] == "link7.m")
    assert first - second == pytest.approx(2.0)  # 2.5 kg then 0.5 kg on the same link


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_two_payload_changes_at_one_time_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    summary = tmp_path / "s.json"
    status = main([
        "run", "payload", "--duration", "0.4", "--payload-change", "0.1:2.5@0.02,0.04,0.13",
        "--payload-change", "0.1:0.5@0.0,0.0,0.1", "--summary", str(summary),
    ])
    line = one_line(capsys.readouterr().err, "iclsafe run payload: error:")
    assert status == 2 and "--payload-change is given twice for t=0.1 s" in line and not summary.exists()


def test_the_payload_change_help_says_it_repeats(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", "payload", "--help"])
    assert "repeatable: every change applies" in " ".join(capsys.readouterr().out.split())


# ------------------------------------------------------------------------------------------ full disks and lost folders
def test_replay_onto_a_full_disk_is_one_line_and_writes_nothing(
    tiny_results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: exit 1, a table with 'ConfigurationError ... differs', then 'recording written to' with no file."""
    from iclsafe.scenarios import scenario as scenario_module

    real = shutil.disk_usage
    monkeypatch.setattr(scenario_module.shutil, "disk_usage", lambda path: real(path)._replace(free=4096))
    rrd = tmp_path / "r.rrd"
    status = main(["replay", str(tiny_results), "--episode", "0", "--mode", "icl", "--rrd", str(rrd)])
    captured = capsys.readouterr()
    line = one_line(captured.err, "iclsafe replay: error:")
    assert status == 2 and "the recording of 0.01 s (10 steps) needs about" in line and "free in" in line, line
    assert "recording written" not in captured.out and list(tmp_path.iterdir()) == []


def test_replay_whose_recording_fails_mid_run_is_one_line_and_keeps_the_earlier_recording(
    tiny_results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    from iclsafe.recording import RerunRecorder

    def full(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(RerunRecorder, "write", full)
    rrd = tmp_path / "r.rrd"
    rrd.write_bytes(b"an earlier recording")
    status = main(["replay", str(tiny_results), "--episode", "0", "--mode", "icl", "--rrd", str(rrd)])
    captured = capsys.readouterr()
    line = one_line(captured.err, "iclsafe replay: error:")
    assert status == 2 and "could not be written (OSError: [Errno 28] No space left on device" in line, line
    assert "the recording there before is untouched" in line and "recording written" not in captured.out
    assert rrd.read_bytes() == b"an earlier recording" and listing(tmp_path) == ["r.rrd"]  # no .r.rrd.partial


def test_a_flush_that_cannot_finish_on_a_full_disk_raises_instead_of_waiting(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """rerun's flush (and save) can wait forever once its writer stopped on a full disk; the recorder's flush polls."""
    from iclsafe.recording import recorder

    class Stuck:
        calls = 0

        def flush(self, *, timeout_sec: float) -> None:
            Stuck.calls += 1
            raise RuntimeError("Flush timed out - not all log messages were sent")

    partial = tmp_path / ".r.rrd.partial"
    partial.write_bytes(b"x")
    monkeypatch.setattr(recorder, "FLUSH_POLL_SECONDS", 0.01)
    real = shutil.disk_usage
    monkeypatch.setattr(recorder.shutil, "disk_usage", lambda path: real(path)._replace(free=0))
    with pytest.raises(OSError) as err:
        recorder.flush_stream(Stuck(), partial)
    assert err.value.errno == errno.ENOSPC and Stuck.calls == 1
    partial.unlink()
    with pytest.raises(FileNotFoundError):
        recorder.flush_stream(Stuck(), partial)


def test_a_parts_folder_deleted_mid_campaign_is_one_line_and_keeps_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: exit 0 with 5 of 6 rows. The rows are written one part each; the folder is deleted after the first."""
    results = tmp_path / "r.parquet"
    real = ResultStore.append

    def append(self: ResultStore, rows: list[EpisodeRow]) -> None:
        for row in rows:
            real(self, [row])
            if self.written_rows == 1:
                shutil.rmtree(parts_dir(self.path))

    monkeypatch.setattr(ResultStore, "append", append)
    status = main(["campaign", "point_mass", *TINY, "--results", str(results)])
    line = one_line(capsys.readouterr().err, "iclsafe campaign: error:")
    assert status == 2, line
    assert f"the parts folder {str(parts_dir(results))!r} vanished while the campaign ran: 1 finished row(s) in it are lost" in line
    assert f"1 row(s) are on disk in {str(results)!r}; --resume runs the lost rows again" in line
    _, rows = read_results(results)
    assert len(rows) == 1 and listing(tmp_path) == ["r.parquet"]
    monkeypatch.undo()
    assert main(["campaign", "point_mass", *TINY, "--results", str(results), "--resume"]) == 0
    assert len(read_results(results)[1]) == 2


def test_a_results_folder_that_turns_read_only_names_where_the_rows_are(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    """Before: 'N row(s) are on disk in ro.parquet', a file that did not exist (the rows were in its parts)."""
    from iclsafe.campaign import store as store_module

    results = tmp_path / "ro.parquet"
    real = store_module.write_file

    def write_file(table, target: Path, *, replace: bool) -> None:  # type: ignore[no-untyped-def]
        if target == results:  # the merge into the results file: its folder is read-only now
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(target))
        real(table, target, replace=replace)

    monkeypatch.setattr(store_module, "write_file", write_file)
    status = main(["campaign", "point_mass", *TINY, "--results", str(results)])
    line = one_line(capsys.readouterr().err, "iclsafe campaign: error:")
    parts = sorted(parts_dir(results).glob("part-*.parquet"))
    assert status == 2 and "(Permission denied): the parts could not be merged into it" in line, line
    assert f"2 row(s) are on disk in {len(parts)} part file(s) in {str(parts_dir(results))!r}" in line
    assert f"{str(results)!r} itself is not written yet" in line and not results.exists()
    assert len(read_results(results)[1]) == 2  # every finished row is kept


# ------------------------------------------------------------------------------------------ the scenario check's limits
def test_a_factory_that_never_returns_is_ended_by_the_check_timeout(tmp_path: Path) -> None:
    """Before: the campaign waited silently until killed."""
    import psutil

    results = tmp_path / "r.parquet"
    started = time.monotonic()
    out = command("campaign", "campaign_factories:never_returns", "--episodes", "1", "--duration", "0.01", "--no-progress",
                  "--results", str(results), "--check-timeout", "2", timeout=120)
    line = one_line(out.stderr, "iclsafe campaign: error:")
    assert out.returncode == 2 and "did not finish within --check-timeout 2 s and was ended" in line, out
    assert time.monotonic() - started < 60 and list(tmp_path.iterdir()) == []
    leftover = [p for p in psutil.process_iter(["cmdline"]) if "never_returns" in " ".join(p.info["cmdline"] or [])]
    assert leftover == []


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_check_timeout_that_is_not_a_positive_time_is_refused(value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["campaign", "point_mass", "--episodes", "1", "--results", str(tmp_path / "r.parquet"), f"--check-timeout={value}"])
    line = one_line(capsys.readouterr().err, "iclsafe campaign: error:")
    assert status == 2 and "--check-timeout must be a positive, finite number of seconds" in line
    assert list(tmp_path.iterdir()) == []


def test_running_out_of_memory_in_the_check_is_not_the_scenarios_fault(tmp_path: Path) -> None:
    """Before: 'scenario ... could not be checked: FatalError: Could not allocate memory' (under ulimit -v)."""
    out = command("campaign", "campaign_factories:out_of_memory", "--episodes", "1", "--duration", "0.01", "--no-progress",
                  "--results", str(tmp_path / "r.parquet"))
    line = one_line(out.stderr, "iclsafe campaign: error:")
    assert out.returncode == 2 and "ran out of memory (FatalError: Could not allocate memory)" in line, out
    assert "not a fault of the scenario" in line and "could not be checked" not in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("err", "memory"), [
    (MemoryError(), True),
    (OSError(errno.ENOMEM, "Cannot allocate memory"), True),
    (ImportError("libXau.so.6: failed to map segment from shared object"), True),
    (RuntimeError("MuJoCo cannot compile 'x.xml': Error: engine error: Could not allocate memory"), True),
    (RuntimeError("boom in episode one"), False),
    (OSError(errno.ENOENT, "No such file or directory"), False),
])
def test_what_counts_as_running_out_of_memory(err: BaseException, memory: bool) -> None:
    from iclsafe.campaign.preflight import out_of_memory

    assert out_of_memory(err) is memory
