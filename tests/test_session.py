"""A run driven one tick at a time (iclsafe/simulation/session.py) against ClosedLoop.run, and a state the caller
moves between ticks.

Left alone, the ticks of a session are the steps of the run with the same arguments, to the bit, on the compiled path
and on the per-step path; a state written into the plant's MjData between ticks is where both paths start the next
step from; the sinks get every row and are closed however the session ends.
"""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe.exceptions import ConfigurationError, FaultError
from iclsafe.scenarios import point_mass
from iclsafe.simulation import LoopSession, TruthChange
from iclsafe.simulation.loop import ClosedLoop

from test_compiled_chunk import COLUMNS, _assert_same, _badly_scaled_walls


class _Collect:
    """A sink that keeps what it was handed: the windows ``(first global step, rows)`` and whether it was closed."""

    def __init__(self) -> None:
        self.windows: list[tuple[int, int]] = []
        self.u: list[np.ndarray] = []
        self.closed = 0

    def write(self, trace, start: int, stop: int) -> None:  # type: ignore[no-untyped-def]
        self.windows.append((trace.first_step + start, stop - start))
        self.u.append(trace.u[start:stop].copy())

    def close(self) -> None:
        self.closed += 1


def _ticked(loop: ClosedLoop, duration: float, push=None, **options):  # type: ignore[no-untyped-def]
    """A session of ``loop`` ticked to its end (``push(session)`` before every tick): ``(outcome, ticks)``."""
    ticks = []
    with LoopSession(loop, duration, keep_trace=True, **options) as session:
        while not session.done:
            if push is not None:
                push(session)
            ticks.append(session.tick())
    assert session.outcome is not None
    return session.outcome, ticks


@pytest.mark.parametrize("chunked", [True, False])
def test_ticks_are_the_runs_steps_bit_for_bit(chunked: bool) -> None:
    """3.5 s of the point mass in icl mode with a truth change at 2 s, chunks of 1000 rows: the session's trace, the
    estimator's end and the plant's state equal the run's, and each Tick is its trace row."""
    change = [TruthChange(2.0, "mass", 2.6)]
    run_loop = point_mass(mode="icl").loop
    run_loop.chunked = chunked
    ran = run_loop.run(3.5, keep_trace=True, chunk_steps=1000, changes=change)
    tick_loop = point_mass(mode="icl").loop
    tick_loop.chunked = chunked
    ticked, ticks = _ticked(tick_loop, 3.5, chunk_steps=1000, changes=change)
    assert ticked.status == ran.status == "completed" and ticked.steps == ran.steps == 3500 == len(ticks)
    assert (ticked.compiled_steps > 3000) == chunked and (ran.compiled_steps > 3000) == chunked
    assert ticked.truth_changes == ran.truth_changes and ticked.certificate_resets == ran.certificate_resets
    for name in COLUMNS:
        assert np.array_equal(getattr(ran.trace, name), getattr(ticked.trace, name), equal_nan=True), name
    ea, eb = run_loop.estimator, tick_loop.estimator
    assert np.array_equal(ea.theta_hat, eb.theta_hat) and ea.theta_ub == eb.theta_ub and ea.n_samples == eb.n_samples
    assert np.array_equal(run_loop.plant.state()[0], tick_loop.plant.state()[0])
    T = ticked.trace
    for k in (0, 1999, 2000, 3499):
        tick = ticks[k]
        assert tick.step == k and tick.time == T.time[k] and np.array_equal(tick.u, T.u[k]) and np.array_equal(tick.h, T.h[k])
        assert np.array_equal(tick.theta_hat, T.theta_hat[k]) and tick.theta_ub == T.theta_ub[k]
    assert not any(t.infeasible or t.fault for t in ticks)


def test_the_infeasible_steps_a_chunk_hands_back_tick_as_they_run() -> None:
    """The walls of tests/test_compiled_chunk.py, infeasible from step 2034 on: ticks on the compiled path (which hands
    those steps to the per-step path) equal the per-step run's steps."""
    ran_loop = _badly_scaled_walls().loop
    ran_loop.chunked = False
    ran = ran_loop.run(2.08, keep_trace=True)
    tick_loop = _badly_scaled_walls().loop
    ticked, ticks = _ticked(tick_loop, 2.08)
    _assert_same((ran, ran_loop), (ticked, tick_loop))
    first = int(ran.trace.infeasible.nonzero()[0][0])
    assert sum(t.infeasible for t in ticks) > 20 and first > 2000 and ticks[first].infeasible and not ticks[first - 1].infeasible


def test_a_state_written_between_ticks_is_where_both_paths_start_the_next_step() -> None:
    """A push: +0.5 m/s on x written into qvel before tick 700. The compiled and the per-step session agree to the bit
    and leave the unpushed run from step 700 on (not before)."""

    def push(session: LoopSession) -> None:
        if session.steps == 700:
            session.data.qvel[0] += 0.5

    outs = []
    for chunked in (True, False):
        loop = point_mass(mode="icl").loop
        loop.chunked = chunked
        outs.append((_ticked(loop, 1.5, push)[0], loop))
    (a, la), (b, lb) = outs
    for name in COLUMNS:
        assert np.array_equal(getattr(a.trace, name), getattr(b.trace, name), equal_nan=True), name
    assert np.array_equal(la.estimator.theta_hat, lb.estimator.theta_hat)
    plain = point_mass(mode="icl").loop.run(1.5, keep_trace=True)
    assert np.array_equal(a.trace.v[:700], plain.trace.v[:700])
    assert a.trace.v[700, 0] == pytest.approx(plain.trace.v[700, 0] + 0.5, abs=1e-12)  # (the step starts pushed)
    assert not np.array_equal(a.trace.u[700:], plain.trace.u[700:])


def test_the_sinks_get_every_row_and_a_session_closed_early_is_interrupted() -> None:
    loop = point_mass(mode="icl").loop
    sink = _Collect()
    session = LoopSession(loop, 1.0, sinks=[sink], chunk_steps=300)
    ticks = [session.tick() for _ in range(650)]
    assert sink.windows == [(0, 300), (300, 300)] and sink.closed == 0  # (full chunks only, while it runs)
    outcome = session.close()
    assert session.close() is outcome and session.done  # (idempotent)
    assert sink.windows == [(0, 300), (300, 300), (600, 50)] and sink.closed == 1
    assert outcome.status == "interrupted" and outcome.stop_reason == "closed after 650 of 1000 steps" and outcome.steps == 650
    assert np.array_equal(np.concatenate(sink.u), np.array([t.u for t in ticks]))
    with pytest.raises(ConfigurationError, match=r"the session is done: 650 of 1000 steps \(ended\)"):
        session.tick()


def test_a_session_used_up_closes_itself_and_refuses_more_ticks() -> None:
    loop = point_mass(mode="icl").loop
    sink = _Collect()
    with LoopSession(loop, 0.01, sinks=[sink]) as session:
        for _ in range(10):
            session.tick()
        assert session.done and session.outcome is not None and session.outcome.status == "completed"
        with pytest.raises(ConfigurationError, match=r"10 of 10 steps \(ended\)"):
            session.tick()
    assert sink.windows == [(0, 10)] and sink.closed == 1


def test_a_state_that_cannot_go_on_ends_the_session_with_the_runs_error() -> None:
    """A NaN written into qpos: the tick raises the plant's FaultError, the session is "stopped" with it, and the sink
    has the rows before and is closed."""
    loop = point_mass(mode="icl").loop
    sink = _Collect()
    with LoopSession(loop, 1.0, sinks=[sink]) as session:
        for _ in range(100):
            session.tick()
        session.data.qpos[0] = np.nan
        with pytest.raises(FaultError, match="non-finite"):
            session.tick()
    outcome = session.outcome
    assert outcome is not None and outcome.status == "stopped" and "non-finite" in (outcome.stop_reason or "")
    assert outcome.steps == 100 and sink.windows == [(0, 100)] and sink.closed == 1


def test_bad_arguments_are_refused_before_the_start() -> None:
    loop = point_mass(mode="icl").loop
    with pytest.raises(ConfigurationError, match="chunk_steps must be an integer >= 1, got 0"):
        LoopSession(loop, 1.0, chunk_steps=0)
    with pytest.raises(ConfigurationError, match="duration"):
        LoopSession(loop, -1.0)


# ------------------------------------------------------------------------------------------ a scenario's session
def _same_summary(a, b) -> None:  # type: ignore[no-untyped-def]
    da, db = a.to_dict(), b.to_dict()
    for timing in ("wall_time_s", "us_per_step", "recording"):  # (the recording: its own path, checked apart)
        da.pop(timing), db.pop(timing)
    assert da == db


def test_a_scenarios_session_gives_the_runs_summary_and_recording(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Scenario.session: 2 s ticked to the end give the summary Scenario.run gives (every field but the wall time), and
    a recording that holds every step."""
    from iclsafe.recording import read_columns

    ran = point_mass(mode="icl").run(2.0, rrd=tmp_path / "run.rrd")
    with point_mass(mode="icl").session(2.0, rrd=tmp_path / "ticks.rrd") as session:
        while not session.done:
            session.tick()
    assert session.result is not None and session.result.summary.status == "completed"
    _same_summary(ran.summary, session.result.summary)
    assert session.result.summary.recording == str(tmp_path / "ticks.rrd")
    assert read_columns(tmp_path / "ticks.rrd", ["/barriers/max_h"])["index"].tolist() == list(range(2000))
    assert np.array_equal(read_columns(tmp_path / "ticks.rrd", ["/control/u"])["/control/u"],
                          read_columns(tmp_path / "run.rrd", ["/control/u"])["/control/u"])


def test_a_scenarios_session_closed_early_has_the_summary_of_its_ticks(tmp_path) -> None:  # type: ignore[no-untyped-def]
    session = point_mass(mode="icl").session(5.0, keep_trace=True)
    for _ in range(1234):
        session.tick()
    session.close()
    result = session.result
    assert result is not None and result.summary.status == "interrupted" and result.summary.steps == 1234
    assert result.summary.stop_reason == "closed after 1234 of 5000 steps" and result.trace.steps == 1234


@pytest.mark.parametrize("bad", [0, 1.5, True])
def test_a_bad_chunk_size_is_refused_before_the_recording_is_opened(tmp_path, bad) -> None:  # type: ignore[no-untyped-def]
    """Scenario.run opened its recording before the loop refused chunk_steps, and left its .partial file behind."""
    scenario = point_mass(mode="icl")
    with pytest.raises(ConfigurationError, match=f"chunk_steps must be an integer >= 1, got {bad!r}"):
        scenario.run(1.0, rrd=tmp_path / "r.rrd", chunk_steps=bad)
    with pytest.raises(ConfigurationError, match=f"chunk_steps must be an integer >= 1, got {bad!r}"):
        scenario.session(1.0, rrd=tmp_path / "s.rrd", chunk_steps=bad)
    assert list(tmp_path.iterdir()) == []


def test_a_trace_that_cannot_fit_is_refused_in_one_line_by_the_loop_too() -> None:
    """ClosedLoop.run and LoopSession keeping 1e9 s of trace: a ConfigurationError naming the estimate (it was NumPy's
    MemoryError, "Unable to allocate 7.28 TiB"); streamed, the same duration needs one chunk and is accepted."""
    loop = point_mass(mode="icl").loop
    for start in (lambda: loop.run(1e9, keep_trace=True), lambda: LoopSession(loop, 1e9, keep_trace=True)):
        with pytest.raises(ConfigurationError, match=r"duration 1e\+09 s \(1000000000000 steps\) needs about .* TB of memory, "
                                                     r"more than 75% of the .* available \(keep_trace=False streams"):
            start()
    session = LoopSession(loop, 1e9)
    assert not session.done and session.tick().step == 0
    assert session.close().status == "interrupted"


def test_a_truth_change_keeps_the_plants_mjdata_and_what_the_caller_set_in_it() -> None:
    """The plant's MjData is the caller's between ticks: a truth change (the plant's model becomes its own copy) keeps
    the same object and what was set in it (a force on the body), and the change takes effect (the mass)."""
    loop = point_mass(mode="icl").loop
    with LoopSession(loop, 0.3, changes=[TruthChange(0.1, "mass", 2.6)]) as session:
        data = session.data
        body = loop.plant.model.nbody - 1
        data.xfrc_applied[body, 2] = 0.25  # (vertical: the slides do not feel it)
        while not session.done:
            session.tick()
            assert session.data is data and data.xfrc_applied[body, 2] == 0.25
    assert loop.plant.true_theta()[0] == pytest.approx(2.6) and session.outcome.truth_changes[0]["step"] == 100


class _CloseInterrupted(_Collect):
    def close(self) -> None:
        super().close()
        if self.closed == 1:
            raise KeyboardInterrupt


def test_a_session_whose_close_is_interrupted_closes_its_sinks_once() -> None:
    loop = point_mass(mode="icl").loop
    sink = _CloseInterrupted()
    session = LoopSession(loop, 1.0, sinks=[sink])
    for _ in range(10):
        session.tick()
    with pytest.raises(KeyboardInterrupt):
        session.close()
    assert session.outcome is not None and session.outcome.steps == 10
    assert session.close() is session.outcome and sink.closed == 1 and sink.windows == [(0, 10)]


def test_a_run_the_loop_refuses_after_the_recording_opened_leaves_no_file(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """The loop checks its own memory after the scenario opened the recording: refused there (memory taken meanwhile),
    the recorder is aborted, for run and for session alike, and no .partial file is left."""
    import iclsafe.simulation.loop as loop_module

    monkeypatch.setattr(loop_module, "available_memory", lambda: 1000)  # (the scenario's own check still passes)
    scenario = point_mass(mode="icl")
    for start in (lambda: scenario.run(1.0, rrd=tmp_path / "r.rrd"), lambda: scenario.session(1.0, rrd=tmp_path / "s.rrd")):
        with pytest.raises(ConfigurationError, match="needs about .* of memory, more than 75% of the 1 kB available"):
            start()
    assert list(tmp_path.iterdir()) == []
