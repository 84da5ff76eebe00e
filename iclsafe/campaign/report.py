"""The campaign's numbers per mode, and every run a user must look at: the table, the JSON summary, the histograms.

The headline statistics (median and worst ``L``, the ratios) are over the runs that completed: a run
that stopped part-way (a fault, a constraint) has numbers of a shorter run, possibly of a state that
diverged, and is listed apart, marked, with where and why it stopped. Every run with a step where
``h > 0``, an infeasible step, a fault, or that did not complete is named with its first time and
step, the barrier rows involved and the reason.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .row import EpisodeRow, rows_to_table
from .settings import CampaignSettings

LISTED_IN_TABLE = 40
"""Runs to look at printed under the table (all of them are in the JSON summary)."""


@dataclass(frozen=True)
class ModeStats:
    """One mode over the campaign's rows.

    Attributes:
        mode: The filter mode.
        episodes: Rows (episodes run in this mode, whatever their status).
        violation_episodes: Episodes with some step where ``h > 0``; violation_steps: those steps, summed.
        infeasible_episodes: Episodes with an infeasible QP step; infeasible_steps: summed.
        certificate_violations: Steps with ``||theta_tilde|| > theta_UB``, summed; certificate_violation_episodes: episodes with one.
        fault_steps: Fault steps, summed; fault_episodes: runs with a fault (also one that stopped the run,
            which ``fault_steps`` does not count); certificate_resets: self-check restarts, summed.
        errors: Rows whose status is not ``completed``: ``stopped`` (an error part-way; numbers of the
            steps that ran) plus ``failed`` (status ``error``: no numbers).
        median_L, worst_L: Median and max of ``L`` over the completed runs (``None`` if none).
        stopped_worst_L: Max of ``L`` over the stopped runs (``None`` if none): not in the headline.
    """

    mode: str
    episodes: int
    violation_episodes: int
    violation_steps: int
    infeasible_episodes: int
    infeasible_steps: int
    certificate_violations: int
    certificate_violation_episodes: int
    fault_steps: int
    certificate_resets: int
    errors: int
    median_L: float | None
    worst_L: float | None
    fault_episodes: int = 0
    stopped: int = 0
    failed: int = 0
    stopped_worst_L: float | None = None


@dataclass(frozen=True)
class CampaignReport:
    """The whole campaign, reduced.

    Attributes:
        settings: The campaign's metadata.
        rows: Rows in the results file; expected: ``episodes * len(modes)``.
        modes: Per mode, in the campaign's order.
        median_robust_over_icl: Median over the episodes (both modes completed, ``L_icl != 0``) of ``L_robust / L_icl``.
        median_icl_over_oracle: Likewise ``L_icl / L_oracle``.
        ratio_episodes: How many episodes each median is over.
        failures: ``{"episode", "mode", "status", "seed_entropy", "seed_spawn_key", "error"}`` of every row not completed.
        look_at: Every run with ``h > 0``, an infeasible step, a fault, or not completed: episode, mode,
            status, the first step/time of each (and the barrier rows involved), where it stopped and why, L.
        check_rejected: Starts inside the safe set that the robust start check rejected, over all episodes.
        check_rejected_episodes: Episodes with at least one such start.
    """

    settings: dict[str, Any]
    rows: int
    expected_rows: int
    modes: dict[str, ModeStats]
    median_robust_over_icl: float | None
    median_icl_over_oracle: float | None
    ratio_episodes: dict[str, int] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)
    look_at: list[dict[str, Any]] = field(default_factory=list)
    check_rejected: int = 0
    check_rejected_episodes: int = 0

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["modes"] = {m: asdict(s) for m, s in self.modes.items()}
        return out

    def table(self, listed: int = LISTED_IN_TABLE) -> str:
        """The per-mode table and the runs to look at (plain text; the same text for the same rows, whatever ran them)."""
        labels: list[tuple[str, str]] = [
            ("episodes", "episodes"),
            ("episodes with h > 0", "violation_episodes"),
            ("steps with h > 0", "violation_steps"),
            ("infeasible episodes", "infeasible_episodes"),
            ("infeasible steps", "infeasible_steps"),
            ("certificate violations (steps)", "certificate_violations"),
            ("certificate resets", "certificate_resets"),
            ("fault steps", "fault_steps"),
            ("runs with a fault", "fault_episodes"),
            ("errors (stopped or failed)", "errors"),
            ("  stopped part-way", "stopped"),
            ("  failed (no numbers)", "failed"),
            ("median L (completed runs)", "median_L"),
            ("worst L (completed runs)", "worst_L"),
            ("worst L of stopped runs *", "stopped_worst_L"),
        ]
        modes = list(self.modes)
        width = max(len(label) for label, _ in labels) + 2
        out = ["".ljust(width) + "".join(m.rjust(14) for m in modes)]
        for label, key in labels:
            cells = [_cell(getattr(self.modes[m], key)) for m in modes]
            out.append(label.ljust(width) + "".join(c.rjust(14) for c in cells))
        out.append("* not in the headline: a stopped run's numbers cover only the steps before it stopped")
        if self.median_robust_over_icl is not None:
            out.append(f"median L_robust / L_icl = {self.median_robust_over_icl:.4g} over {self.ratio_episodes['robust_over_icl']} episodes")
        if self.median_icl_over_oracle is not None:
            out.append(f"median L_icl / L_oracle = {self.median_icl_over_oracle:.6g} over {self.ratio_episodes['icl_over_oracle']} episodes")
        out.append(
            f"starts rejected by the robust start check: {self.check_rejected} in {self.check_rejected_episodes} episode(s) "
            "(an episode's start is drawn again until the robust filter keeps its first second)"
        )
        if self.rows != self.expected_rows:
            out.append(f"rows: {self.rows} of {self.expected_rows} (the campaign is not finished: --resume continues it)")
        if self.look_at:
            out.append(f"runs to look at ({len(self.look_at)}: h > 0, infeasible steps, a fault, or not completed):")
            out.extend("  " + describe_run(run) for run in self.look_at[:listed])
            if len(self.look_at) > listed:
                out.append(f"  ... and {len(self.look_at) - listed} more (every one is in the --summary JSON, key look_at)")
        return "\n".join(out)


def _cell(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}" if value == 0 or abs(value) >= 1e-3 else f"{value:.3e}"
    return str(value)


def _at(time_s: float | None, step: int | None) -> str:
    return f"t={time_s:.4g} s (step {step})"


def describe_run(run: dict[str, Any]) -> str:
    """One line about a run to look at (an entry of :attr:`CampaignReport.look_at`)."""
    parts = [f"episode {run['episode']} {run['mode']}: {run['status']}"]
    if run["status"] == "stopped":
        where = f" at {_at(run['stopped_at_time'], run['stopped_at_step'])}" if run.get("stopped_at_step") is not None else ""
        parts[0] += f"{where}: {run['reason']}"
    elif run["status"] == "error":
        parts[0] += f": {run['reason']}"
    if run.get("violation_steps"):
        rows = ", ".join(run["violation_barriers"]) or "?"
        parts.append(f"h > 0 on {run['violation_steps']} step(s) from {_at(run['first_violation_time'], run['first_violation_step'])}, rows {rows}")
    if run.get("infeasible_steps"):
        rows = ", ".join(run["infeasible_barriers"]) or "none needing slack"
        parts.append(
            f"infeasible on {run['infeasible_steps']} step(s) from {_at(run['first_infeasible_time'], run['first_infeasible_step'])}, rows {rows}"
        )
    if run.get("first_fault_step") is not None:
        cause = run["first_fault_cause"] or "?"
        if run["status"] == "stopped" and run.get("stopped_at_step") == run["first_fault_step"] and cause in (run["reason"] or ""):
            cause = "the one that stopped it"
        parts.append(f"first fault at {_at(run['first_fault_time'], run['first_fault_step'])} ({run['fault_steps'] or 0} fault steps counted): {cause}")
    if run.get("L") is not None:
        mark = " [stopped: not in the headline]" if run["status"] != "completed" else ""
        parts.append(f"max h {_cell(run['max_barrier'])}, L {_cell(run['L'])}{mark}")
    return "; ".join(parts)


def _median(values: Sequence[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def _as_table(rows: Sequence[EpisodeRow] | pa.Table) -> pa.Table:
    if isinstance(rows, pa.Table):
        return rows
    return rows_to_table(list(rows), {})


def _column(table: pa.Table, name: str, fill: float = 0.0) -> np.ndarray:
    return np.asarray(pc.fill_null(table[name], fill).to_numpy(), dtype=float) if table.num_rows else np.zeros(0)


_LOOK_AT_COLUMNS = (
    "episode", "mode", "status", "error", "steps", "max_barrier", "L", "barrier_violation_steps", "infeasible_steps",
    "fault_steps", "stopped_at_step", "stopped_at_time", "first_violation_step", "first_violation_time", "violation_barriers",
    "first_infeasible_step", "first_infeasible_time", "infeasible_barriers", "first_fault_step", "first_fault_time",
    "first_fault_cause", "seed_entropy", "seed_spawn_key",
)


def summarize(settings: CampaignSettings, rows: Sequence[EpisodeRow] | pa.Table) -> CampaignReport:
    """The report of ``rows`` (one per (episode, mode), as :class:`EpisodeRow` or an Arrow table) of the campaign ``settings``."""
    table = _as_table(rows)
    n = table.num_rows
    mode = np.asarray(table["mode"].to_numpy(zero_copy_only=False), dtype=object) if n else np.zeros(0, dtype=object)
    status = np.asarray(table["status"].to_numpy(zero_copy_only=False), dtype=object) if n else np.zeros(0, dtype=object)
    completed = status == "completed"
    stopped = status == "stopped"
    L = _column(table, "L", math.nan)
    finite_L = np.isfinite(L)
    violations, infeasible = _column(table, "barrier_violation_steps"), _column(table, "infeasible_steps")
    certificate, faults = _column(table, "bound_violation_steps"), _column(table, "fault_steps")
    resets = _column(table, "certificate_resets")
    faulted = np.asarray(pc.is_valid(table["first_fault_step"]).to_numpy(zero_copy_only=False), dtype=bool) if n else np.zeros(0, bool)
    stats: dict[str, ModeStats] = {}
    for m in settings.modes:
        mine = mode == m
        headline = L[mine & completed & finite_L].tolist()
        apart = L[mine & stopped & finite_L].tolist()
        stats[m] = ModeStats(
            mode=m,
            episodes=int(mine.sum()),
            violation_episodes=int((mine & (violations > 0)).sum()),
            violation_steps=int(violations[mine].sum()),
            infeasible_episodes=int((mine & (infeasible > 0)).sum()),
            infeasible_steps=int(infeasible[mine].sum()),
            certificate_violations=int(certificate[mine].sum()),
            certificate_violation_episodes=int((mine & (certificate > 0)).sum()),
            fault_steps=int(faults[mine].sum()),
            certificate_resets=int(resets[mine].sum()),
            errors=int((mine & ~completed).sum()),
            median_L=_median(headline),
            worst_L=max(headline) if headline else None,
            fault_episodes=int((mine & ((faults > 0) | faulted)).sum()),
            stopped=int((mine & stopped).sum()),
            failed=int((mine & (status == "error")).sum()),
            stopped_worst_L=max(apart) if apart else None,
        )
    ratios = ratio_values(table)
    rejected: dict[int, int] = {}
    if n and "check_rejected" in table.column_names:
        for episode, count in zip(table["episode"].to_pylist(), table["check_rejected"].to_pylist()):
            if count is not None:
                rejected[int(episode)] = int(count)
    flagged = ~completed | (violations > 0) | (infeasible > 0) | (faults > 0) | faulted
    picked = table.select(list(_LOOK_AT_COLUMNS)).filter(pa.array(flagged)).to_pylist() if n else []
    order = {m: k for k, m in enumerate(settings.modes)}
    picked.sort(key=lambda r: (r["episode"], order.get(r["mode"], len(order))))
    look_at = [_look_at(r) for r in picked]
    return CampaignReport(
        settings=settings.metadata(),
        rows=n,
        expected_rows=settings.episodes * len(settings.modes),
        modes=stats,
        median_robust_over_icl=_median(ratios["robust_over_icl"]),
        median_icl_over_oracle=_median(ratios["icl_over_oracle"]),
        ratio_episodes={k: len(v) for k, v in ratios.items()},
        failures=[
            {"episode": r["episode"], "mode": r["mode"], "status": r["status"], "seed_entropy": r["seed_entropy"],
             "seed_spawn_key": list(r["seed_spawn_key"]), "error": r["error"]}
            for r in picked if r["status"] != "completed"
        ],
        look_at=look_at,
        check_rejected=sum(rejected.values()),
        check_rejected_episodes=sum(1 for c in rejected.values() if c > 0),
    )


def _look_at(r: dict[str, Any]) -> dict[str, Any]:
    L = r["L"] if r["L"] is not None and math.isfinite(r["L"]) else None
    return {
        "episode": r["episode"], "mode": r["mode"], "status": r["status"], "reason": r["error"], "steps": r["steps"],
        "stopped_at_step": r["stopped_at_step"], "stopped_at_time": r["stopped_at_time"],
        "violation_steps": r["barrier_violation_steps"], "first_violation_step": r["first_violation_step"],
        "first_violation_time": r["first_violation_time"], "violation_barriers": list(r["violation_barriers"] or []),
        "infeasible_steps": r["infeasible_steps"], "first_infeasible_step": r["first_infeasible_step"],
        "first_infeasible_time": r["first_infeasible_time"], "infeasible_barriers": list(r["infeasible_barriers"] or []),
        "fault_steps": r["fault_steps"], "first_fault_step": r["first_fault_step"], "first_fault_time": r["first_fault_time"],
        "first_fault_cause": r["first_fault_cause"], "max_barrier": r["max_barrier"], "L": L,
        "in_headline": r["status"] == "completed",
        "seed_entropy": r["seed_entropy"], "seed_spawn_key": list(r["seed_spawn_key"]),
    }


def ratio_values(rows: Sequence[EpisodeRow] | pa.Table) -> dict[str, list[float]]:
    """Per episode, ``L_robust / L_icl`` and ``L_icl / L_oracle`` where both runs completed and the divisor is nonzero."""
    table = _as_table(rows)
    out: dict[str, list[float]] = {"robust_over_icl": [], "icl_over_oracle": []}
    if not table.num_rows:
        return out
    by_episode: dict[int, dict[str, float]] = {}
    keep = pc.and_(pc.equal(table["status"], "completed"), pc.is_finite(pc.fill_null(table["L"], math.nan)))
    chosen = table.select(["episode", "mode", "L"]).filter(keep)
    for e, m, value in zip(chosen["episode"].to_pylist(), chosen["mode"].to_pylist(), chosen["L"].to_pylist()):
        by_episode.setdefault(e, {})[m] = value
    for Ls in by_episode.values():
        for key, (a, b) in {"robust_over_icl": ("robust", "icl"), "icl_over_oracle": ("icl", "oracle")}.items():
            if a in Ls and b in Ls and Ls[b] != 0:
                out[key].append(Ls[a] / Ls[b])
    return out


def write_plots(settings: CampaignSettings, rows: Sequence[EpisodeRow] | pa.Table, directory: str | Path) -> list[Path]:
    """Histograms (needs matplotlib, the ``plots`` extra): ``L`` per mode (completed runs), and ``L_robust / L_icl``.

    Returns the files written (:func:`plot_files` names them before anything runs).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = _as_table(rows)
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    files = plot_files(out)
    written: list[Path] = []
    fig, ax = plt.subplots(figsize=(7, 4))
    status = table["status"].to_pylist()
    modes = table["mode"].to_pylist()
    Ls = table["L"].to_pylist()
    for mode in settings.modes:
        values = [L for s, m, L in zip(status, modes, Ls) if m == mode and s == "completed" and L is not None and math.isfinite(L)]
        if values:
            ax.hist(values, bins=30, alpha=0.5, label=f"{mode} ({len(values)})")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("L = max h over the last third of the run (<= 0 is safe), completed runs")
    ax.set_ylabel("episodes")
    ax.set_title(f"{settings.scenario}: {settings.episodes} episodes x {settings.duration:g} s")
    ax.legend()
    fig.tight_layout()
    written.append(files[0])
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    ratios = ratio_values(table)["robust_over_icl"]
    if ratios:
        fig, ax = plt.subplots(figsize=(7, 4))
        positive = [v for v in ratios if v > 0]
        ax.hist([math.log10(v) for v in positive], bins=30)
        ax.set_xlabel("log10(L_robust / L_icl)")
        ax.set_ylabel("episodes")
        ax.set_title(f"{settings.scenario}: how much closer icl lets the state come ({len(positive)} episodes)")
        fig.tight_layout()
        written.append(files[1])
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written


def plot_files(directory: str | Path) -> list[Path]:
    """The files :func:`write_plots` may write in ``directory``."""
    out = Path(directory)
    return [out / "campaign_L.png", out / "campaign_ratio.png"]
