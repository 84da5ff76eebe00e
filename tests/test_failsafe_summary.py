"""Issue 9: the running aggregates equal the whole-trace reduction; summaries and JSON never hold NaN."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iclsafe import ConfigurationError
from iclsafe.simulation import EstimatorEnd, RunAggregates, RunEnding, RunSummary, Trace, check_output_path, write_json

THETA = np.array([1.5, 0.8, 0.3])


def synthetic_trace(n: int, seed: int) -> Trace:
    rng = np.random.default_rng(seed)
    trace = Trace.allocate(n, nq=2, nv=2, n_points=2, n_reference=2, m=2, d=3, p=3)
    trace.h[:] = rng.normal(-0.5, 0.4, (n, 3))
    trace.theta_hat[:] = THETA + rng.normal(0, 0.1, (n, 3))
    trace.theta_ub[:] = np.abs(rng.normal(0.15, 0.05, n))
    trace.active[:] = rng.random(n) < 0.4
    trace.infeasible[:] = rng.random(n) < 0.05
    trace.fault[:] = rng.random(n) < 0.02
    trace.time[:] = np.arange(n) * 0.001
    trace.steps = n
    return trace


def reference_reduction(trace: Trace, dt: float) -> dict:
    """The pre-streaming summary arithmetic, on the whole trace."""
    n = trace.steps
    hmax = trace.h[:n].max(axis=1)
    error = np.linalg.norm(trace.theta_hat[:n] - THETA, axis=1)
    per_bin = max(int(round(0.1 / dt)), 1)
    return {
        "max_barrier": float(hmax.max()),
        "series": [float(hmax[i : i + per_bin].max()) for i in range(0, n, per_bin)],
        "barrier_violation_steps": int(np.count_nonzero(hmax > 0)),
        "bound_violation_steps": int(np.count_nonzero(error > trace.theta_ub[:n])),
        "infeasible_steps": int(np.count_nonzero(trace.infeasible[:n])),
        "active_fraction": float(np.mean(trace.active[:n])),
        "fault_steps": int(np.count_nonzero(trace.fault[:n])),
        "theta_error_initial": float(error[0]),
    }


@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(1, 1500),
    cuts=st.lists(st.integers(1, 1499), max_size=12),
    dt=st.sampled_from([0.001, 0.002, 0.003, 0.05, 0.2]),
    seed=st.integers(0, 10_000),
)
def test_chunked_aggregates_equal_the_whole_trace(n: int, cuts: list[int], dt: float, seed: int) -> None:
    trace = synthetic_trace(n, seed)
    edges = sorted({0, n, *(c for c in cuts if c < n)})
    agg = RunAggregates(dt, THETA)
    for a, b in zip(edges, edges[1:]):
        chunk = Trace.allocate(b - a, nq=2, nv=2, n_points=2, n_reference=2, m=2, d=3, p=3)
        for name in ("h", "theta_hat", "theta_ub", "active", "infeasible", "fault", "time"):
            getattr(chunk, name)[:] = getattr(trace, name)[a:b]
        chunk.first_step, chunk.steps = a, b - a
        agg.write(chunk, 0, b - a)
    ref = reference_reduction(trace, dt)
    assert agg.steps == n
    assert agg.max_barrier == ref["max_barrier"] and agg.series() == ref["series"]
    assert agg.barrier_violation_steps == ref["barrier_violation_steps"]
    assert agg.bound_violation_steps == ref["bound_violation_steps"]
    assert agg.infeasible_steps == ref["infeasible_steps"] and agg.fault_steps == ref["fault_steps"]
    assert agg.active_fraction == ref["active_fraction"] and agg.theta_error_initial == ref["theta_error_initial"]


def test_chunks_must_be_contiguous() -> None:
    trace = synthetic_trace(10, 0)
    agg = RunAggregates(0.001, THETA)
    agg.write(trace, 0, 5)
    with pytest.raises(ConfigurationError, match="expected step 5"):
        agg.write(trace, 6, 10)


def summary_of(agg: RunAggregates, **kw) -> RunSummary:  # type: ignore[no-untyped-def]
    """``from_aggregates`` with the estimator's and the ending's fields given flat (``status=...``, ``theta_ub_final=...``)."""
    estimator = dict(theta_names=("a", "b", "c"), theta_hat_initial=THETA, theta_hat_final=THETA, theta_ub_final=0.1, lambda_min_final=0.0)
    ending = {}
    for key in list(kw):
        if key in estimator:
            estimator[key] = kw.pop(key)
        elif key in ("status", "stop_reason", "first_fault"):
            ending[key] = kw.pop(key)
    return RunSummary.from_aggregates(agg, scenario="s", mode="icl", estimator=EstimatorEnd(**estimator), ending=RunEnding(**ending),
                                      wall_time_s=0.0, recording=None, **kw)


def no_nan_json(data: object, tmp_path: Path) -> dict:
    path = tmp_path / "s.json"
    write_json(data, path)
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))


def test_zero_steps_gives_nulls_with_reasons(tmp_path: Path) -> None:
    s = summary_of(RunAggregates(0.001, THETA), status="interrupted", stop_reason="SIGINT")
    data = no_nan_json(s.to_dict(), tmp_path)
    for name in ("theta_error_initial", "max_barrier", "filter_active_fraction", "us_per_step"):
        assert data[name] is None and data["null_reasons"][name] == "no step ran"
    assert data["stopped_at"] == {"time": 0.0, "step": 0} and data["max_barrier_series"]["values"] == []
    assert s.late_peak() is None and s.peak_between(0.0) is None


def test_non_finite_values_become_null_with_a_reason(tmp_path: Path) -> None:
    trace = synthetic_trace(300, 1)
    trace.h[100:200] = math.nan  # a whole 0.1 s bin of non-finite barrier values
    agg = RunAggregates(0.001, THETA)
    agg.write(trace, 0, 300)
    s = summary_of(agg, theta_hat_final=np.array([math.nan, 1.0, 2.0]), theta_ub_final=math.inf)
    data = no_nan_json(s.to_dict(), tmp_path)
    assert data["theta_hat_final"] == [None, 1.0, 2.0] and data["theta_bound_final"] is None
    assert data["theta_error_final"] is None
    assert data["max_barrier_series"]["values"][1] is None and math.isfinite(data["max_barrier"])
    assert {"theta_hat_final", "theta_bound_final", "theta_error_final", "max_barrier_series"} <= set(data["null_reasons"])


def test_status_must_be_known() -> None:
    with pytest.raises(ConfigurationError, match="status must be one of"):
        summary_of(RunAggregates(0.001, THETA), status="crashed")


def test_write_json_never_writes_nan(tmp_path: Path) -> None:
    data = no_nan_json({"a": math.nan, "b": [1.0, math.inf], "c": {"d": -math.inf}}, tmp_path)
    assert data == {"a": None, "b": [1.0, None], "c": {"d": None}}


def test_check_output_path(tmp_path: Path) -> None:
    assert check_output_path(tmp_path / "new" / "deeper" / "x.json", "summary") == tmp_path / "new" / "deeper" / "x.json"
    assert (tmp_path / "new" / "deeper").is_dir() and list((tmp_path / "new" / "deeper").iterdir()) == []
    with pytest.raises(ConfigurationError, match="is a directory"):
        check_output_path(tmp_path, "summary")
    with pytest.raises(ConfigurationError, match="exists and is not a regular file"):
        check_output_path("/dev/null", "recording")
    with pytest.raises(ConfigurationError, match="no file can be created in '/proc'"):
        check_output_path("/proc/x.json", "summary")
    with pytest.raises(ConfigurationError, match="path is empty"):
        check_output_path("", "summary")
