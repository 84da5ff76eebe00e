"""One results row: an (episode, mode) run reduced to its numbers, and its Arrow schema."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from ..episode import EpisodeSpec

if TYPE_CHECKING:  # the campaign driver never loads the simulation stack
    from ..simulation import RunSummary

STATUSES = ("completed", "stopped", "error")
"""``completed``: the run went the whole duration. ``stopped``: an iclsafe error stopped it part-way
(the numbers cover the steps that ran; ``error`` is the message). ``error``: the episode raised before
a run could start, or the worker failed (no numbers; ``error`` says why)."""

_F, _I, _S = pa.float64(), pa.int64(), pa.string()
_NAMES = pa.list_(_S)
ARROW_TYPES: dict[str, pa.DataType] = {
    "episode": _I, "mode": _S, "seed_entropy": _I, "seed_spawn_key": pa.list_(_I),
    "theta_true": pa.list_(_F), "theta_hat_0": pa.list_(_F), "q0": pa.list_(_F),
    "reference_phase": _F, "reference_scale": _F, "icl_gain_factor": _F, "check_rejected": _I,
    "status": _S, "error": _S, "steps": _I, "max_barrier": _F, "L": _F,
    "barrier_violation_steps": _I, "infeasible_steps": _I, "bound_violation_steps": _I, "fault_steps": _I,
    "certificate_resets": _I, "theta_error_initial": _F, "theta_error_final": _F, "theta_bound_final": _F,
    "stopped_at_step": _I, "stopped_at_time": _F,
    "first_violation_step": _I, "first_violation_time": _F, "violation_barriers": _NAMES,
    "first_infeasible_step": _I, "first_infeasible_time": _F, "infeasible_barriers": _NAMES,
    "first_fault_step": _I, "first_fault_time": _F, "first_fault_cause": _S,
    "wall_time_s": _F,
}

NOT_REPRODUCED = ("wall_time_s",)
"""Columns a replay does not reproduce (everything else must be equal)."""


@dataclass(frozen=True)
class EpisodeRow:
    """One (episode, mode) of a campaign. Units: s, and the scenario's units for ``theta``, ``q`` and ``h``.

    Attributes:
        episode, mode: Which run.
        seed_entropy, seed_spawn_key: The episode's seed (``SeedSequence(entropy, spawn_key=...)``).
        theta_true, theta_hat_0, q0: The draws (empty when the episode failed before they were made).
        reference_phase [rad], reference_scale [-], icl_gain_factor [-]: The other draws (``None`` likewise).
        check_rejected: Starts inside the safe set that the robust start check rejected before this
            episode's (``EpisodeSpec.check_rejected``; ``None`` when the episode failed before its draw).
        status: ``completed``, ``stopped`` or ``error`` (see :data:`STATUSES`); error: the message, or ``None``.
        steps: Physics steps that ran.
        max_barrier: Max of every ``h_i`` over the run (``<= 0``: safe).
        L: Max of ``h`` over the last third of the run (:meth:`RunSummary.late_peak`).
        barrier_violation_steps: Steps with some ``h_i > 0``; infeasible_steps: steps where the QP had no
            solution; bound_violation_steps: steps with ``||theta_tilde|| > theta_UB`` (certificate violations);
            fault_steps: steps with a fault; certificate_resets: self-check restarts.
        theta_error_initial, theta_error_final: ``||theta_true - theta_hat||`` at the start and the end.
        theta_bound_final: ``theta_UB`` at the end.
        stopped_at_step, stopped_at_time: The first step that did not complete in a ``stopped`` run
            (``error`` says why); ``None`` for a completed run.
        first_violation_step, first_violation_time: The first step with some ``h_i > 0`` (``None``: none);
            violation_barriers: every barrier row with ``h_i > 0`` on some step.
        first_infeasible_step, first_infeasible_time: The first infeasible QP step; infeasible_barriers:
            every row that needed slack on some infeasible step.
        first_fault_step, first_fault_time, first_fault_cause: The first fault, including one that
            stopped the run (which ``fault_steps`` does not count).
        wall_time_s: Wall time of the whole unit (drawing, building, running) [s]; not reproduced by a replay.
    """

    episode: int
    mode: str
    seed_entropy: int
    seed_spawn_key: tuple[int, ...]
    theta_true: tuple[float, ...]
    theta_hat_0: tuple[float, ...]
    q0: tuple[float, ...]
    reference_phase: float | None
    reference_scale: float | None
    icl_gain_factor: float | None
    check_rejected: int | None
    status: str
    error: str | None
    steps: int | None
    max_barrier: float | None
    L: float | None
    barrier_violation_steps: int | None
    infeasible_steps: int | None
    bound_violation_steps: int | None
    fault_steps: int | None
    certificate_resets: int | None
    theta_error_initial: float | None
    theta_error_final: float | None
    theta_bound_final: float | None
    stopped_at_step: int | None
    stopped_at_time: float | None
    first_violation_step: int | None
    first_violation_time: float | None
    violation_barriers: tuple[str, ...]
    first_infeasible_step: int | None
    first_infeasible_time: float | None
    infeasible_barriers: tuple[str, ...]
    first_fault_step: int | None
    first_fault_time: float | None
    first_fault_cause: str | None
    wall_time_s: float

    @property
    def key(self) -> tuple[int, str]:
        return (self.episode, self.mode)

    @classmethod
    def from_summary(
        cls, spec: EpisodeSpec, mode: str, summary: RunSummary, *, status: str, error: str | None, wall_time_s: float,
    ) -> "EpisodeRow":
        """The row of a run that started (``status`` ``completed`` or ``stopped``)."""
        stopped = summary.stopped_at if status != "completed" else None
        violation = getattr(summary, "first_violation", None) or {}
        infeasible = getattr(summary, "first_infeasible", None) or {}
        fault = summary.first_fault or {}
        return cls(
            **_draws(spec, mode), status=status, error=error, steps=int(summary.steps),
            max_barrier=summary.max_barrier, L=summary.late_peak(),
            barrier_violation_steps=int(summary.barrier_violation_steps), infeasible_steps=int(summary.infeasible_steps),
            bound_violation_steps=int(summary.bound_violation_steps), fault_steps=int(summary.fault_steps),
            certificate_resets=len(summary.certificate_resets), theta_error_initial=summary.theta_error_initial,
            theta_error_final=summary.theta_error_final, theta_bound_final=summary.theta_bound_final,
            stopped_at_step=_int(stopped.get("step")) if stopped else None,
            stopped_at_time=_float(stopped.get("time")) if stopped else None,
            first_violation_step=_int(violation.get("step")), first_violation_time=_float(violation.get("time")),
            violation_barriers=tuple(str(b) for b in violation.get("barriers", ())),
            first_infeasible_step=_int(infeasible.get("step")), first_infeasible_time=_float(infeasible.get("time")),
            infeasible_barriers=tuple(str(b) for b in infeasible.get("barriers", ())),
            first_fault_step=_int(fault.get("step")), first_fault_time=_float(fault.get("time")),
            first_fault_cause=None if fault.get("cause") is None else " ".join(str(fault["cause"]).split()),
            wall_time_s=float(wall_time_s),
        )

    @classmethod
    def failed(
        cls, episode: int, mode: str, seed_entropy: int, seed_spawn_key: tuple[int, ...], error: str,
        *, spec: EpisodeSpec | None = None, wall_time_s: float = 0.0,
    ) -> "EpisodeRow":
        """An error row: no numbers, the message and the seed (and the draws when they were made)."""
        draws: dict[str, Any] = _draws(spec, mode) if spec is not None else {
            "episode": int(episode), "mode": mode, "seed_entropy": int(seed_entropy),
            "seed_spawn_key": tuple(int(k) for k in seed_spawn_key), "theta_true": (), "theta_hat_0": (), "q0": (),
            "reference_phase": None, "reference_scale": None, "icl_gain_factor": None, "check_rejected": None,
        }
        empty: dict[str, Any] = dict.fromkeys(
            ["steps", "max_barrier", "L", "barrier_violation_steps", "infeasible_steps", "bound_violation_steps",
             "fault_steps", "certificate_resets", "theta_error_initial", "theta_error_final", "theta_bound_final",
             "stopped_at_step", "stopped_at_time", "first_violation_step", "first_violation_time",
             "first_infeasible_step", "first_infeasible_time", "first_fault_step", "first_fault_time", "first_fault_cause"],
        )
        empty["violation_barriers"] = ()
        empty["infeasible_barriers"] = ()
        return cls(**draws, **empty, status="error", error=" ".join(str(error).split()), wall_time_s=float(wall_time_s))

    def to_dict(self) -> dict[str, Any]:
        """The row as plain Python values (tuples as lists, non-finite floats as ``None``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, float) and not math.isfinite(value):
                value = None
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "EpisodeRow":
        """Inverse of :meth:`to_dict` (e.g. a row read back from Parquet)."""
        values: dict[str, Any] = {}
        for f in fields(cls):
            value = data.get(f.name)
            values[f.name] = tuple(value) if isinstance(value, list) else value
        return cls(**values)

    def mismatches(self, other: "EpisodeRow") -> list[str]:
        """The columns (except :data:`NOT_REPRODUCED`) where ``other`` differs: exact equality, ``None`` equal to ``None``."""
        a, b = self.to_dict(), other.to_dict()
        return [name for name in ARROW_TYPES if name not in NOT_REPRODUCED and a[name] != b[name]]


def _int(value: Any) -> int | None:
    return None if value is None else int(value)


def _float(value: Any) -> float | None:
    return None if value is None else float(value)


def _draws(spec: EpisodeSpec, mode: str) -> dict[str, Any]:
    return {
        "episode": int(spec.episode), "mode": mode, "seed_entropy": int(spec.seed_entropy),
        "seed_spawn_key": tuple(int(k) for k in spec.seed_spawn_key),
        "theta_true": tuple(float(x) for x in spec.theta_true), "theta_hat_0": tuple(float(x) for x in spec.theta_hat_0),
        "q0": tuple(float(x) for x in (spec.q0 or ())), "reference_phase": float(spec.reference_phase),
        "reference_scale": float(spec.reference_scale), "icl_gain_factor": float(spec.icl_gain_factor),
        "check_rejected": int(spec.check_rejected),
    }


def arrow_schema(metadata: dict[bytes, bytes] | None = None) -> pa.Schema:
    """The results file's schema, with the campaign metadata."""
    assert list(ARROW_TYPES) == [f.name for f in fields(EpisodeRow)], "ARROW_TYPES must list EpisodeRow's fields in order"
    return pa.schema([(name, kind) for name, kind in ARROW_TYPES.items()], metadata=metadata)


def rows_to_table(rows: list[EpisodeRow], metadata: dict[bytes, bytes]) -> pa.Table:
    """``rows`` as an Arrow table with the campaign metadata."""
    schema = arrow_schema(metadata)
    dicts = [r.to_dict() for r in rows]
    return pa.Table.from_pydict({name: [d[name] for d in dicts] for name in ARROW_TYPES}, schema=schema)
