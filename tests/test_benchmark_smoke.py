"""A short smoke run of the benchmark: it runs and writes valid JSON (no timing is asserted)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

from conftest import REPO


def test_benchmark_quick_run_writes_json(tmp_path: Path) -> None:
    out_json = tmp_path / "bench.json"
    out = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_loop.py"), "--quick", "--json", str(out_json)],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )
    assert out.returncode == 0, out.stderr
    data = json.loads(out_json.read_text())
    for scenario in ("point_mass", "paper_example", "two_link_arm"):
        r = data[scenario]
        for key in ("bare_us", "full_us", "full_rec_us", "ratio_full_bare", "ratio_rec_full", "full_numpy_us", "ratio_numpy_full"):
            assert isinstance(r[key], float) and math.isfinite(r[key]) and r[key] > 0, (scenario, key)
        assert set(r["stages"]) == {"nominal", "barrier_rows", "qp", "plant", "icl", "trace", "compiled", "recording"}
        assert r["stages_numpy"]["barrier_rows"] > 0  # the rows, timed inside the filter (the chunks' are in "compiled")
        # all three run in compiled chunks (the paper's form with its compiled regressor): every step is in
        # "compiled", none on the per-step path's stages; the NumPy path has no chunks
        assert r["stages"]["compiled"] > 0 and r["stages"]["barrier_rows"] == 0.0 and r["stages"]["qp"] == 0.0
        assert r["stages_numpy"]["compiled"] == 0
        routes = r["qp_routes"]
        assert "piqp_persistent" in routes and "qpsolvers:piqp" in routes
        assert routes["piqp_persistent"]["worst_violation"] <= 1e-7  # the fast path solves the recorded QPs
        assert routes["qpsolvers:piqp"]["max_diff_vs_piqp"] <= 1e-5  # and agrees with the qpsolvers route
    assert "point_mass" in out.stdout and "full/bare" in out.stdout


def test_tightness_quick_run_reports_the_box_oracle(tmp_path: Path) -> None:
    """benchmarks/tightness.py on the point mass, robust, 1 s: the box columns are there, the robust rows are never below
    the true worst of Theta's models (a sound row), and their ratio to it is at least 1."""
    out_json = tmp_path / "tightness.json"
    out = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "tightness.py"), "--quick", "--models", "point_mass", "--modes", "robust",
         "--samples", "2", "--json", str(out_json)],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )
    assert out.returncode == 0, out.stderr
    (run,) = json.loads(out_json.read_text())["runs"]
    assert run["box_models"] == 8 + 2 + 1 and run["box_checked"] == run["box_false_infeasible"] == 0
    for kind, t in run["per_type"].items():
        assert t["below_box"] == 0, kind
        assert 1.0 - 1e-6 <= t["box_ratio_median"] <= t["box_ratio_p99"], kind
    assert "box med" in out.stdout
