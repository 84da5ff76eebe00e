"""Issue 9 through the demo command line: every stop leaves a summary, outputs and inputs checked up front."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import DEMOS, MODELS, REPO, run_demo
from iclsafe.recording import read_columns
from test_recording import rerun_cli


def start_demo(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(DEMOS / "point_mass.py"), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )


def wait_for(path: Path, process: subprocess.Popen[str], timeout: float = 120.0) -> None:
    """Until ``path`` exists (the recorder opened it: the run is about to start)."""
    deadline = time.monotonic() + timeout
    while not path.exists():
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def verify(rrd: Path) -> None:
    out = subprocess.run([rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "verified without error" in out.stdout + out.stderr


def recorded_steps(rrd: Path) -> list[int]:
    return read_columns(rrd, ["/barriers/max_h"])["index"].tolist()


def one_line_error(out: subprocess.CompletedProcess[str] | tuple[str, str], prog: str = "point_mass.py") -> str:
    stderr = out[1] if isinstance(out, tuple) else out.stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert "Traceback" not in stderr, stderr
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: "), stderr
    return lines[0]


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_at_two_seconds_leaves_summary_and_verifiable_recording(tmp_path: Path, signum: int, status: int) -> None:
    rrd, js = tmp_path / "pm.rrd", tmp_path / "pm.json"
    # 200 s: about 5 s of wall time in compiled chunks, so the signal lands inside the run (the demo's default 60 s
    # took under 2 s with the kernels cached, and a signal that came after the run found the process exiting)
    process = start_demo("--duration", "200", "--rrd", str(rrd), "--summary", str(js))
    wait_for(tmp_path / ".pm.rrd.partial", process)
    time.sleep(2.0)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == status, stderr
    assert "Traceback" not in stderr
    name = signal.Signals(signum).name
    assert f"interrupted by {name}" in stderr
    summary = json.loads(js.read_text())
    assert summary["status"] == "interrupted" and summary["stop_reason"] == name
    steps = summary["steps"]
    assert 0 < steps < 200_000 and summary["stopped_at"] == {"time": steps * 0.001, "step": steps}
    assert summary["duration"] == steps * 0.001 and summary["requested_duration"] == 200.0
    assert summary["recording"] == str(rrd) and not (tmp_path / ".pm.rrd.partial").exists()
    verify(rrd)
    assert recorded_steps(rrd) == list(range(steps))


def test_compare_interrupted_in_its_second_mode_keeps_the_first(tmp_path: Path) -> None:
    js = tmp_path / "cmp.json"
    # 60 s a mode: in compiled chunks a mode takes about 3 s of wall time (20 s of it took 1 s: icl had finished
    # within the 1.5 s this test once waited)
    process = start_demo("--compare", "--duration", "60", "--rrd", str(tmp_path / "c.rrd"), "--summary", str(js))
    wait_for(tmp_path / ".c_icl.rrd.partial", process)  # robust finished, icl started
    time.sleep(0.5)  # let icl run some steps (a run stopped before its first step leaves no recording, by design)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 143, stderr
    data = json.loads(js.read_text())
    assert set(data) == {"robust", "icl", "ratios"} and data["ratios"] == {}
    assert data["robust"]["status"] == "completed" and data["robust"]["steps"] == 60_000
    assert data["icl"]["status"] == "interrupted" and 0 < data["icl"]["steps"] < 60_000
    assert not (tmp_path / "c_oracle.rrd").exists()
    verify(tmp_path / "c_icl.rrd")
    assert recorded_steps(tmp_path / "c_icl.rrd") == list(range(data["icl"]["steps"]))


def test_mid_run_error_writes_the_stopped_summary(tmp_path: Path) -> None:
    """A joint limit reached mid-run stops it with a ModelError: one line, exit 2, summary 'stopped'."""
    model = tmp_path / "ranged.xml"
    model.write_text((MODELS / "point_mass.xml").read_text().replace('damping="0.8"', 'damping="0.8" range="-0.5 0.5"'))
    rrd, js = tmp_path / "r.rrd", tmp_path / "r.json"
    out = run_demo("point_mass.py", "--model", str(model), "--duration", "20", "--rrd", str(rrd), "--summary", str(js))
    assert out.returncode == 2
    line = one_line_error(out)
    assert "constraint forces became active" in line and f"summary of the run so far written to {js}" in line
    summary = json.loads(js.read_text())
    assert summary["status"] == "stopped" and summary["stop_reason"].startswith("constraint forces became active")
    assert 0 < summary["steps"] < 20_000 and summary["stopped_at"]["step"] == summary["steps"]
    verify(rrd)
    assert recorded_steps(rrd) == list(range(summary["steps"]))


def test_huge_duration_refused_up_front_with_the_estimate(tmp_path: Path) -> None:
    rrd = tmp_path / "big.rrd"
    rrd.write_bytes(b"previous recording")
    out = run_demo("point_mass.py", "--duration", "1e9", "--rrd", str(rrd), "--summary", str(tmp_path / "s.json"))
    assert out.returncode == 2
    line = one_line_error(out)
    assert "duration 1e+09 s (1000000000000 steps) needs about" in line and "of memory" in line
    assert out.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.rrd"]  # no .partial, no summary
    assert rrd.read_bytes() == b"previous recording"


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--rrd", "/proc/x.rrd"], "cannot write the recording '/proc/x.rrd': no file can be created in '/proc'"),
        (["--summary", "/proc/x.json"], "cannot write the summary '/proc/x.json': no file can be created in '/proc'"),
        (["--rrd", "@/same", "--summary", "@/same"], "the recording and the summary would both be written to"),
        (["--rrd", "@"], "the recording path '@' is a directory; give a file name inside it"),
        (["--summary", "@"], "the summary path '@' is a directory"),
        (["--rrd", "@/file/x.rrd"], "cannot write the recording '@/file/x.rrd': its directory '@/file' cannot be created"),
    ],
)
def test_output_paths_checked_before_the_run(tmp_path: Path, args: list[str], expected: str) -> None:
    (tmp_path / "file").write_text("a file, not a directory")
    args = [a.replace("@", str(tmp_path)) for a in args]
    out = run_demo("point_mass.py", "--duration", "1", *args)
    assert out.returncode == 2
    assert expected.replace("@", str(tmp_path)) in one_line_error(out)
    assert out.stdout == ""  # nothing ran
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_nan_initial_q_fails_up_front_and_keeps_the_recording(tmp_path: Path) -> None:
    rrd = tmp_path / "good.rrd"
    first = run_demo("point_mass.py", "--duration", "0.5", "--rrd", str(rrd))
    assert first.returncode == 0, first.stderr
    good = rrd.read_bytes()
    out = run_demo("point_mass.py", "--duration", "1", "--initial-q", "nan", "0.45", "--rrd", str(rrd))
    assert out.returncode == 2
    assert "initial_q must be finite, got [nan, 0.45]" in one_line_error(out)
    assert rrd.read_bytes() == good and sorted(p.name for p in tmp_path.iterdir()) == ["good.rrd"]


def test_three_joint_model_with_matching_initial_q(tmp_path: Path) -> None:
    text = (MODELS / "point_mass.xml").read_text()
    text = text.replace('<joint name="y" type="slide" axis="0 1 0" damping="0.3"/>',
                        '<joint name="y" type="slide" axis="0 1 0" damping="0.3"/><joint name="z" type="slide" axis="0 0 1"/>')
    text = text.replace('<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>',
                        '<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/><motor name="fz" joint="z" gear="1" ctrlrange="-20 20"/>')
    model = tmp_path / "three.xml"
    model.write_text(text)
    out = run_demo("point_mass.py", "--model", str(model), "--initial-q", "0", "0.45", "0", "--duration", "1",
                   "--rrd", str(tmp_path / "m.rrd"))
    assert out.returncode == 2
    assert "the nominal controller ComputedTorque does not fit the model (nq=3, nv=3, 3 inputs" in one_line_error(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["three.xml"]  # no stray .partial


def test_huge_icl_gain_refused_with_the_limit() -> None:
    out = run_demo("point_mass.py", "--duration", "1", "--icl-gain", "1e12")
    assert out.returncode == 2
    line = one_line_error(out)
    assert "gain (k_CL)=1e+12 is too large for dt=0.001 s" in line and "use k_CL <= 6.71e+10" in line
