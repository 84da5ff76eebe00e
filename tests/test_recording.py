"""Recordings: every physics step present, values equal to the run's, valid .rrd files."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from iclsafe import UnsafeInitialStateError
from iclsafe.recording import read_columns
from iclsafe.scenarios import PointMassConfig, point_mass


def rerun_cli() -> str:
    candidate = Path(sys.executable).parent / "rerun"
    return str(candidate) if candidate.exists() else (shutil.which("rerun") or "rerun")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("rec") / "pm.rrd"
    scenario = point_mass(mode="icl")
    result = scenario.run(3.0, rrd=path)
    return path, scenario, result


def test_every_step_is_recorded_with_the_in_memory_values(recorded) -> None:  # type: ignore[no-untyped-def]
    path, scenario, result = recorded
    trace = result.trace
    n = trace.steps
    entities = ["/barriers/h", "/barriers/psi", "/estimate/bound", "/control/u", "/control/u_nom", "/estimate/lambda_min"]
    cols = read_columns(path, entities)
    np.testing.assert_array_equal(cols["index"], np.arange(n))
    np.testing.assert_array_equal(cols["/barriers/h"], trace.h[:n])
    np.testing.assert_array_equal(cols["/barriers/psi"], trace.psi[:n])
    np.testing.assert_array_equal(cols["/control/u"], trace.u[:n])
    np.testing.assert_array_equal(cols["/control/u_nom"], trace.u_nom[:n])
    bound = np.column_stack([trace.theta_error(scenario.theta_true), trace.theta_ub[:n]])
    np.testing.assert_array_equal(cols["/estimate/bound"], bound)
    np.testing.assert_array_equal(cols["/estimate/lambda_min"][:, 0], trace.lambda_min[:n])
    assert result.summary.recording == str(path)


def test_sim_time_timeline_matches(recorded) -> None:  # type: ignore[no-untyped-def]
    path, _, result = recorded
    cols = read_columns(path, ["/barriers/max_h"], index="sim_time")
    seconds = cols["index"].astype("timedelta64[ns]").astype(np.int64) * 1e-9
    np.testing.assert_allclose(seconds, result.trace.time[: result.trace.steps], atol=1e-9)
    np.testing.assert_array_equal(cols["/barriers/max_h"][:, 0], result.trace.max_barrier())


def test_rrd_verify_passes(recorded) -> None:  # type: ignore[no-untyped-def]
    path, _, _ = recorded
    out = subprocess.run([rerun_cli(), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "verified without error" in (out.stdout + out.stderr)


def test_a_failing_start_leaves_an_existing_recording_untouched(tmp_path: Path) -> None:
    path = tmp_path / "keep.rrd"
    path.write_bytes(b"previous recording")
    scenario = point_mass(config=replace(PointMassConfig(), initial_q=(0.0, 0.05)))
    with pytest.raises(UnsafeInitialStateError, match="keep_out"):
        scenario.run(1.0, rrd=path)
    assert path.read_bytes() == b"previous recording"


def test_reading_back_without_the_catalog_extra_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Without rerun's catalog extra (datafusion) reading a recording back is a ConfigurationError that says what to install."""
    import sys

    from iclsafe import ConfigurationError

    monkeypatch.setitem(sys.modules, "datafusion", None)  # (import datafusion now raises ImportError)
    with pytest.raises(ConfigurationError, match=r"needs rerun-sdk\[catalog\] \(datafusion is not installed\)"):
        read_columns(tmp_path / "missing.rrd", ["/barriers/max_h"])


LOADED = r"""
import sys
from iclsafe.scenarios import point_mass
rrd = sys.argv[1] if len(sys.argv) > 1 else None
result = point_mass(mode="icl").run(0.01, rrd=rrd)
print(result.summary.steps, [m for m in ("rerun", "qpsolvers", "piqp") if m in sys.modules])
"""


def test_rerun_is_loaded_only_by_a_run_that_records_and_qpsolvers_only_by_its_solvers(tmp_path: Path) -> None:
    """What a warm start does not pay for: a run without a recording never imports rerun, and the default solver
    (the compiled projection) never imports qpsolvers or piqp."""
    from conftest import REPO

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    plain = subprocess.run([sys.executable, "-c", LOADED], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout.split()[0] == "10" and plain.stdout.strip().endswith("[]"), plain.stdout
    recorded = subprocess.run([sys.executable, "-c", LOADED, str(tmp_path / "r.rrd")], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=600)
    assert recorded.returncode == 0, recorded.stderr
    assert recorded.stdout.strip() == "10 ['rerun']" and (tmp_path / "r.rrd").stat().st_size > 1000


# A recording whose file writer is stuck: its unfinished file is a pipe nobody reads, so rerun's writer blocks once
# the pipe is full, as it can on a full disk. The recorder gives up after its flush stalls (FLUSH_STALL_SECONDS,
# shortened here), and the process must still exit: rerun's at-exit flush of that stream would wait forever.
_STUCK_WRITER = """
import os, sys, time
import numpy as np
from pathlib import Path
from iclsafe.recording import recorder
from iclsafe.files import partial_path
recorder.FLUSH_STALL_SECONDS = 2.0
path = Path(sys.argv[1])
fifo = partial_path(path)
os.mkfifo(fifo)
reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # never read: the writer blocks once the pipe is full
rec = recorder.RerunRecorder(path, names={"barriers": ("a",), "theta": ("m",), "inputs": ("x",)}, theta_true=np.ones(1))
stream = rec._stream
for k in range(200):
    stream.log("/filler", recorder.rr.Points3D(np.random.rand(2000, 3)))
started = time.monotonic()
try:
    rec.abort()
except OSError as error:
    print("abort:", error.errno, round(time.monotonic() - started, 1), flush=True)
print("exists:", os.path.exists(fifo), flush=True)
"""


def test_a_recording_whose_writer_is_stuck_is_given_up_and_the_process_still_exits(tmp_path: Path) -> None:
    path = tmp_path / "stuck.rrd"
    done = subprocess.run([sys.executable, "-c", _STUCK_WRITER, str(path)], capture_output=True, text=True, timeout=120, check=False)
    lines = done.stdout.splitlines()
    assert done.returncode == 0, done.stderr[-2000:]
    assert lines[0].startswith("abort: 5 ") and 2.0 <= float(lines[0].split()[-1]) < 30, lines  # EIO after the stall
    assert lines[1] == "exists: False" and not path.exists()


def test_the_drawn_safe_set_is_each_zero_level_where_the_other_barriers_hold() -> None:
    """The outline the world view draws: per barrier, runs of its own zero level (its boundary's points) where every
    other barrier of the set is <= 0; the others are evaluated in one compiled call each, equal to their own
    ``value`` to the bit, and the parts dropped are where one of them is > 0."""
    from iclsafe.barriers.dispatch import values_at
    from iclsafe.recording.recorder import safe_set_outline

    scenario = point_mass(mode="icl")
    bset = scenario.loop.barrier_sets[0]
    lower, upper = scenario.drawing.lower, scenario.drawing.upper
    outline = safe_set_outline(bset, lower, upper)
    assert set(outline) == {b.name for b in bset.barriers}
    kept = dropped = 0
    for barrier in bset.barriers:
        others = [b for b in bset.barriers if b is not barrier]
        for line in barrier.boundary(lower, upper):
            for b in others:
                assert np.array_equal(values_at(b, line), b.value(line))
            inside = np.all([b.value(line) <= 1e-9 for b in others], axis=0)
            dropped += int(np.sum(~inside))
        runs = outline[barrier.name]
        for run in runs:
            assert len(run) >= 2 and np.max(np.abs(barrier.value(run))) < 1e-6
            assert max(float(np.max(b.value(run))) for b in others) <= 1e-9
            kept += len(run)
    assert kept > 0 and dropped > 0  # (the square's corners cut each side's line)
