"""The point-mass demo through its command line, as a user runs it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import MODELS, run_demo

SUMMARY_KEYS = {
    "scenario": str, "mode": str, "physics_dt": float, "duration": float, "steps": int,
    "theta_names": list, "theta_true": list, "theta_hat_initial": list, "theta_hat_final": list,
    "theta_error_initial": float, "theta_error_final": float, "theta_bound_final": float,
    "max_barrier": float, "max_barrier_series": dict, "barrier_violation_steps": int,
    "bound_violation_steps": int, "infeasible_steps": int, "filter_active_fraction": float,
    "wall_time_s": float, "us_per_step": float, "recording": (str, type(None)),
    "status": str, "stop_reason": type(None), "stopped_at": type(None), "requested_duration": float,
    "lambda_min_final": float, "lambda_min_series": dict, "fault_steps": int, "first_fault": type(None), "rejected_increments": int,
    "null_reasons": dict, "certificate_resets": list, "truth_changes": list, "theta_true_final": list,
    "first_violation": type(None), "first_infeasible": type(None),
}


def check_summary_shape(summary: dict) -> None:
    assert set(summary) == set(SUMMARY_KEYS)
    assert summary["status"] == "completed" and summary["null_reasons"] == {}
    for key, kind in SUMMARY_KEYS.items():
        assert isinstance(summary[key], kind), (key, summary[key])
    assert summary["max_barrier_series"]["dt"] == 0.1
    n_bins = round(summary["duration"] / 0.1)
    assert len(summary["max_barrier_series"]["values"]) == n_bins
    assert max(summary["max_barrier_series"]["values"]) == summary["max_barrier"]
    lam = summary["lambda_min_series"]
    assert lam["dt"] == 0.1 and len(lam["values"]) == n_bins
    assert summary["certificate_resets"] == [] and summary["truth_changes"] == []
    assert summary["theta_true_final"] == summary["theta_true"]
    assert lam["values"] == sorted(lam["values"]) and 0.0 < lam["values"][-1] <= summary["lambda_min_final"]  # (the final is one update later)


def test_demo_end_to_end(tmp_path: Path) -> None:
    rrd, js = tmp_path / "pm.rrd", tmp_path / "pm.json"
    out = run_demo("point_mass.py", "--duration", "1.5", "--rrd", str(rrd), "--summary", str(js))
    assert out.returncode == 0, out.stderr
    summary = json.loads(js.read_text())
    check_summary_shape(summary)
    assert summary["scenario"] == "point_mass" and summary["mode"] == "icl"
    assert summary["steps"] == 1500 and summary["physics_dt"] == 0.001
    assert summary["theta_names"] == ["mass", "damping_x", "damping_y"]
    assert summary["theta_true"] == [1.5, 0.8, 0.3]
    assert summary["barrier_violation_steps"] == 0 and summary["infeasible_steps"] == 0
    assert summary["max_barrier"] < 0
    assert summary["recording"] == str(rrd) and rrd.stat().st_size > 10_000
    assert "max h =" in out.stdout and "theta_UB final" in out.stdout


def test_compare_prints_modes_side_by_side(tmp_path: Path) -> None:
    js = tmp_path / "cmp.json"
    out = run_demo("point_mass.py", "--compare", "--duration", "1", "--summary", str(js), "--rrd", str(tmp_path / "c.rrd"))
    assert out.returncode == 0, out.stderr
    data = json.loads(js.read_text())
    assert set(data) == {"robust", "icl", "oracle", "ratios"}
    for mode in ("robust", "icl", "oracle"):
        check_summary_shape(data[mode])
        assert data[mode]["mode"] == mode
        assert (tmp_path / f"c_{mode}.rrd").exists()
    assert "L_robust / L_icl" in out.stdout
    header = [line for line in out.stdout.splitlines() if "robust" in line and "oracle" in line and "icl" in line][0]
    assert header.index("robust") < header.index("icl") < header.index("oracle")


def test_other_true_values_through_model_flag(heavy_model: Path, tmp_path: Path) -> None:
    js = tmp_path / "heavy.json"
    out = run_demo("point_mass.py", "--model", str(heavy_model), "--duration", "1", "--summary", str(js))
    assert out.returncode == 0, out.stderr
    assert json.loads(js.read_text())["theta_true"] == [2.7, 0.3, 0.8]


def _renamed_joint_model(tmp_path: Path) -> Path:
    text = (MODELS / "point_mass.xml").read_text().replace('joint name="x"', 'joint name="px"').replace('joint="x"', 'joint="px"')
    path = tmp_path / "renamed.xml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--model", "/no/such/model.xml"], "MJCF file not found: '/no/such/model.xml'"),
        (["--model", "@renamed@"], "declared uncertain joint 'x' does not exist in the model; its joints are ['px', 'y']"),
        (["--theta-hat-0", "9", "1", "1"], "theta_hat_0=[9.0, 1.0, 1.0] lies outside Theta=Box(lower=[1.0, 0.0, 0.0], upper=[3.0, 1.5, 1.5])"),
        (["--window", "0"], "window (Delta t) must be positive and finite, got 0.0"),
        (["--window", "-0.2"], "window (Delta t) must be positive and finite, got -0.2"),
        (["--icl-gain", "0"], "gain (k_CL) must be positive and finite, got 0.0"),
        (["--icl-gain", "-3"], "gain (k_CL) must be positive and finite, got -3.0"),
        (["--initial-q", "0", "2"], "the initial state q=[0.0, 2.0] is outside the safe set: barrier 'upper_right' has h=0.707107 > 0"),
        (["--initial-q", "0", "0"], "barrier 'keep_out' has h=0.2 > 0"),
        (["--duration", "0"], "duration must be positive and finite, got 0.0"),
    ],
)
def test_bad_input_gets_a_clear_error_without_traceback(args: list[str], expected: str, tmp_path: Path) -> None:
    args = [str(_renamed_joint_model(tmp_path)) if a == "@renamed@" else a for a in args]
    summary = tmp_path / "old.json"
    summary.write_text('{"kept": true}')
    duration = [] if "--duration" in args else ["--duration", "0.5"]  # (a flag given twice is refused on its own)
    out = run_demo("point_mass.py", *duration, *args, "--summary", str(summary))
    assert out.returncode == 2
    assert expected in out.stderr, out.stderr
    assert out.stderr.startswith("point_mass.py: error: ")
    assert "Traceback" not in out.stderr
    assert json.loads(summary.read_text()) == {"kept": True}  # nothing already written is lost


def test_bad_mode_is_an_argparse_error() -> None:
    out = run_demo("point_mass.py", "--mode", "fast")
    assert out.returncode == 2
    assert "invalid choice: 'fast'" in out.stderr and "Traceback" not in out.stderr
