"""A run of a :class:`~iclsafe.simulation.ClosedLoop` driven one control tick at a time, from a loop of the caller's own.

:meth:`ClosedLoop.run <iclsafe.simulation.ClosedLoop.run>` owns the loop: it steps until the duration is done. A
simulation of your own (a viewer, a perturbation, other controllers, a logger between steps) wants the opposite: it
calls the safety controller once per tick and looks at the MuJoCo data in between. :class:`LoopSession` is that::

    with LoopSession(scenario.loop, duration=10.0) as session:
        while not session.done:
            tick = session.tick()            # one physics step: nominal, filter, mj_step, ICL update, trace row
            data = session.data              # the plant's MjData: read it, draw it, push it
            data.xfrc_applied[body] = push   # (seen by the next tick, and by the estimator's data)
    outcome = session.outcome                # a LoopOutcome, as run() gives

Each tick is step ``k`` of the run that :meth:`ClosedLoop.run` would make with the same arguments, done by the same
code: where the loop has compiled chunks (:attr:`ClosedLoop.chunk_refusal` is empty) one call of the compiled step for
one step, else the per-step path. Left alone between ticks, the ticks give the run's numbers bit for bit. A tick
measures the state from the plant's ``MjData`` as it is when the tick starts, so a state the caller wrote between ticks
(``qpos``, ``qvel``) is where the next step starts from, for the filter and for the estimator's data alike. A force the
caller adds (``xfrc_applied``, ``qfrc_applied``) is outside the controller's model: the filter's rows do not know it,
and the estimator's data then carry it as a model error, which its self-check may answer with a certificate restart.
A truth change (``changes``) keeps the same ``MjData`` object and what the caller set in it.

The sinks (running aggregates, a recording) get the rows every ``chunk_steps`` ticks and at :meth:`close`, which
closes them; an exception in a tick ends the session (the sinks closed, :attr:`outcome` says how) and is raised.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..estimator import steps_in
from ..exceptions import ConfigurationError
from .changes import TruthChange
from .loop import DEFAULT_CHUNK_STEPS, ClosedLoop, LoopOutcome, TraceSink, _Sinks, checked_chunk_steps


class Tick(NamedTuple):
    """What one tick did (copies, the caller's to keep).

    Attributes:
        step: The global step ``k`` (0 for the first tick).
        time: Its time ``k dt`` [s].
        u: The input applied to the plant, shape ``(m,)``.
        u_nom: The nominal controller's input, shape ``(m,)``.
        h: The barrier values at the step's start, shape ``(d,)`` (``<= 0`` inside the safe set).
        theta_hat: The estimate the step used, shape ``(p,)``.
        theta_ub: The certified bound on the estimate's error the step used.
        infeasible: The filter found no input meeting every row (it applied its least-violating one).
        fault: The step was marked faulty (a filter fault or a refused data increment: ``Trace.fault``).
        certificate_reset: The estimator's self-check restarted its certificate after this step.
    """

    step: int
    time: float
    u: NDArray[np.float64]
    u_nom: NDArray[np.float64]
    h: NDArray[np.float64]
    theta_hat: NDArray[np.float64]
    theta_ub: float
    infeasible: bool
    fault: bool
    certificate_reset: bool


class LoopSession:
    """One run of ``loop``, ``duration`` seconds at most, advanced one physics step per :meth:`tick` (module docstring).

    Args:
        loop: The closed loop. The session resets it and checks its start now, as a run does; use one session of a
            loop at a time (they share the plant and the estimator).
        duration: The most simulated time [s] the session runs, a whole number of steps; :attr:`done` once reached.
        sinks: Receive the rows chunk by chunk, in this order, as :meth:`ClosedLoop.run`'s.
        keep_trace: Keep every row (:attr:`outcome`'s ``trace``).
        chunk_steps: Rows per chunk handed to the sinks.
        changes: Changes of the true parameters, applied to the plant before the tick of their step.
        reset: Reset the loop and check its start first (the default); ``False`` is for a caller that has just done
            both itself (as :meth:`~iclsafe.scenarios.Scenario.session` does).

    Raises:
        ConfigurationError, UnsafeInitialStateError, ModelError: As :meth:`ClosedLoop.run` before its first step.
    """

    def __init__(
        self, loop: ClosedLoop, duration: float, *, sinks: Sequence[TraceSink] = (), keep_trace: bool = False,
        chunk_steps: int = DEFAULT_CHUNK_STEPS, changes: Sequence[TruthChange] = (), reset: bool = True,
    ) -> None:
        n = steps_in(duration, loop.dynamics.dt, "duration")
        chunk = checked_chunk_steps(chunk_steps)
        if reset:
            loop.reset()
            loop.check_initial_state()
        self.loop = loop
        self._keep_trace = bool(keep_trace)
        self._run = loop._start(n, chunk, self._keep_trace, changes)
        self._sinks = _Sinks(sinks, self._run.trace)
        self._chunk: tuple[int, int, int, list[float]] | None = None  # (c0, c1, base, clock) of the chunk now
        self._started = time.perf_counter()
        self._closing = False
        self.outcome: LoopOutcome | None = None
        """How the session ended, once it has (:meth:`close`, or a tick that raised)."""

    # ------------------------------------------------------------------ state
    @property
    def data(self) -> mujoco.MjData:
        """The plant's ``MjData`` (a :class:`~iclsafe.plants.MujocoPlant`'s): the state the next tick starts from."""
        data = getattr(self.loop.plant, "data", None)
        if data is None:
            raise ConfigurationError(f"the plant is a {type(self.loop.plant).__name__}, which has no MjData")
        return data

    @property
    def steps(self) -> int:
        """Ticks done so far (the next tick is this global step)."""
        return self._run.steps

    @property
    def done(self) -> bool:
        """The duration is used up, or the session has ended."""
        return self.outcome is not None or self._run.steps >= self._run.n

    # ------------------------------------------------------------------- ticks
    def tick(self) -> Tick:
        """One physics step of the closed loop from the plant's state now (module docstring).

        Raises:
            ConfigurationError: The session is done (its duration used up, or closed).
            IclSafeError, KeyboardInterrupt, ...: What ended the run in this tick, as :meth:`ClosedLoop.run` reports it
                in ``LoopOutcome.error``; the sinks have their rows and are closed, :attr:`outcome` is set.
        """
        run, loop = self._run, self.loop
        if self.done:
            raise ConfigurationError(
                f"the session is done: {run.steps} of {run.n} steps ({'ended' if self.outcome is not None else 'duration used up'}); "
                "start a new LoopSession"
            )
        k = run.steps
        try:
            if self._chunk is None:
                c0 = k - k % run.chunk_steps
                c1 = min(run.n, c0 + run.chunk_steps)
                base, clock = loop._begin_chunk(run, c0, c1)
                self._chunk = (c0, c1, base, clock)
            c0, c1, base, clock = self._chunk
            row = base + k - c0
            run.q, run.v = loop.plant.state()  # (the caller may have moved the state since the last tick)
            loop._next_steps(run, c0, k - c0, base, k - c0 + 1, clock)
            if run.steps == c1:
                self._chunk = None
                loop._end_chunk(run, self._sinks)
        except BaseException as err:  # (as run's finally: whatever ends it, the sinks get their rows and are closed)
            self._close(loop._ended_by(run, err, None))
            raise
        T = run.trace
        if run.steps == run.n:
            self.close()
        return Tick(
            k, float(T.time[row]), T.u[row].copy(), T.u_nom[row].copy(), T.h[row].copy(), T.theta_hat[row].copy(),
            float(T.theta_ub[row]), bool(T.infeasible[row]), bool(T.fault[row]), bool(T.reset[row]),
        )

    # -------------------------------------------------------------------- end
    def close(self) -> LoopOutcome:
        """End the session: the sinks get their last rows and are closed; returns :attr:`outcome` (idempotent). A
        session closed before its duration is "interrupted" (reason "closed after N of M steps")."""
        if self.outcome is None:
            run = self._run
            ending = ("completed", None, None) if run.steps == run.n else (
                "interrupted", f"closed after {run.steps} of {run.n} steps", None)
            self._close(ending)
        assert self.outcome is not None
        return self.outcome

    def _close(self, ending: tuple[str, str | None, BaseException | None]) -> None:
        """Finish the sinks once (an interrupt during it does not finish them again) and set :attr:`outcome`."""
        if self._closing:
            return
        self._closing = True
        run, loop = self._run, self.loop
        try:
            ending = loop._finish(run, self._sinks, ending)
        finally:
            self.outcome = loop._outcome(run, self._sinks, time.perf_counter() - self._started, *ending, self._keep_trace)
            self._ended()

    def _ended(self) -> None:
        """Called once :attr:`outcome` is set (for a subclass that derives more from it)."""

    def __enter__(self) -> LoopSession:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.outcome is None:
            if isinstance(exc[1], BaseException):
                self._close(self.loop._ended_by(self._run, exc[1], None))
            else:
                self.close()
