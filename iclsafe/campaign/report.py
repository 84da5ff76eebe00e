"""The campaign's numbers per mode: the final table, the JSON summary and the histograms."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .row import EpisodeRow
from .settings import CampaignSettings


@dataclass(frozen=True)
class ModeStats:
    """One mode over the campaign's rows.

    Attributes:
        mode: The filter mode.
        episodes: Rows (episodes run in this mode, whatever their status).
        violation_episodes: Episodes with some step where ``h > 0``; violation_steps: those steps, summed.
        infeasible_episodes: Episodes with an infeasible QP step; infeasible_steps: summed.
        certificate_violations: Steps with ``||theta_tilde|| > theta_UB``, summed; certificate_violation_episodes: episodes with one.
        fault_steps: Fault steps, summed; certificate_resets: self-check restarts, summed.
        errors: Rows whose status is not ``completed`` (``stopped`` or ``error``).
        median_L, worst_L: Median and max of ``L`` over the rows that have one (``None`` if none).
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
    """

    settings: dict[str, Any]
    rows: int
    expected_rows: int
    modes: dict[str, ModeStats]
    median_robust_over_icl: float | None
    median_icl_over_oracle: float | None
    ratio_episodes: dict[str, int] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["modes"] = {m: asdict(s) for m, s in self.modes.items()}
        return out

    def table(self) -> str:
        """The per-mode table (plain text; the same text for the same rows, whatever ran them)."""
        labels: list[tuple[str, str]] = [
            ("episodes", "episodes"),
            ("episodes with h > 0", "violation_episodes"),
            ("steps with h > 0", "violation_steps"),
            ("infeasible episodes", "infeasible_episodes"),
            ("infeasible steps", "infeasible_steps"),
            ("certificate violations (steps)", "certificate_violations"),
            ("certificate resets", "certificate_resets"),
            ("fault steps", "fault_steps"),
            ("errors (stopped or failed)", "errors"),
            ("median L", "median_L"),
            ("worst L", "worst_L"),
        ]
        modes = list(self.modes)
        width = max(len(label) for label, _ in labels) + 2
        out = ["".ljust(width) + "".join(m.rjust(14) for m in modes)]
        for label, key in labels:
            cells = [_cell(getattr(self.modes[m], key)) for m in modes]
            out.append(label.ljust(width) + "".join(c.rjust(14) for c in cells))
        if self.median_robust_over_icl is not None:
            out.append(f"median L_robust / L_icl = {self.median_robust_over_icl:.4g} over {self.ratio_episodes['robust_over_icl']} episodes")
        if self.median_icl_over_oracle is not None:
            out.append(f"median L_icl / L_oracle = {self.median_icl_over_oracle:.6g} over {self.ratio_episodes['icl_over_oracle']} episodes")
        if self.rows != self.expected_rows:
            out.append(f"rows: {self.rows} of {self.expected_rows} (the campaign is not finished: --resume continues it)")
        return "\n".join(out)


def _cell(value: Any) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}" if value == 0 or abs(value) >= 1e-3 else f"{value:.3e}"
    return str(value)


def _median(values: Sequence[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def summarize(settings: CampaignSettings, rows: Sequence[EpisodeRow]) -> CampaignReport:
    """The report of ``rows`` (one per (episode, mode)) of the campaign ``settings``."""
    stats: dict[str, ModeStats] = {}
    for mode in settings.modes:
        mine = [r for r in rows if r.mode == mode]
        Ls = [r.L for r in mine if r.L is not None and math.isfinite(r.L)]
        stats[mode] = ModeStats(
            mode=mode,
            episodes=len(mine),
            violation_episodes=sum(1 for r in mine if (r.barrier_violation_steps or 0) > 0),
            violation_steps=sum(r.barrier_violation_steps or 0 for r in mine),
            infeasible_episodes=sum(1 for r in mine if (r.infeasible_steps or 0) > 0),
            infeasible_steps=sum(r.infeasible_steps or 0 for r in mine),
            certificate_violations=sum(r.bound_violation_steps or 0 for r in mine),
            certificate_violation_episodes=sum(1 for r in mine if (r.bound_violation_steps or 0) > 0),
            fault_steps=sum(r.fault_steps or 0 for r in mine),
            certificate_resets=sum(r.certificate_resets or 0 for r in mine),
            errors=sum(1 for r in mine if r.status != "completed"),
            median_L=_median(Ls),
            worst_L=max(Ls) if Ls else None,
        )
    ratios = ratio_values(rows)
    return CampaignReport(
        settings=settings.metadata(),
        rows=len(rows),
        expected_rows=settings.episodes * len(settings.modes),
        modes=stats,
        median_robust_over_icl=_median(ratios["robust_over_icl"]),
        median_icl_over_oracle=_median(ratios["icl_over_oracle"]),
        ratio_episodes={k: len(v) for k, v in ratios.items()},
        failures=[
            {"episode": r.episode, "mode": r.mode, "status": r.status, "seed_entropy": r.seed_entropy,
             "seed_spawn_key": list(r.seed_spawn_key), "error": r.error}
            for r in rows if r.status != "completed"
        ],
    )


def ratio_values(rows: Sequence[EpisodeRow]) -> dict[str, list[float]]:
    """Per episode, ``L_robust / L_icl`` and ``L_icl / L_oracle`` where both runs completed and the divisor is nonzero."""
    by_episode: dict[int, dict[str, float]] = {}
    for r in rows:
        if r.status == "completed" and r.L is not None and math.isfinite(r.L):
            by_episode.setdefault(r.episode, {})[r.mode] = r.L
    out: dict[str, list[float]] = {"robust_over_icl": [], "icl_over_oracle": []}
    for Ls in by_episode.values():
        for key, (a, b) in {"robust_over_icl": ("robust", "icl"), "icl_over_oracle": ("icl", "oracle")}.items():
            if a in Ls and b in Ls and Ls[b] != 0:
                out[key].append(Ls[a] / Ls[b])
    return out


def write_plots(settings: CampaignSettings, rows: Sequence[EpisodeRow], directory: str | Path) -> list[Path]:
    """Histograms (needs matplotlib, the ``plots`` extra): ``L`` per mode, and ``L_robust / L_icl``. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    fig, ax = plt.subplots(figsize=(7, 4))
    for mode in settings.modes:
        Ls = [r.L for r in rows if r.mode == mode and r.L is not None and math.isfinite(r.L)]
        if Ls:
            ax.hist(Ls, bins=30, alpha=0.5, label=f"{mode} ({len(Ls)})")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("L = max h over the last third of the run (<= 0 is safe)")
    ax.set_ylabel("episodes")
    ax.set_title(f"{settings.scenario}: {settings.episodes} episodes x {settings.duration:g} s")
    ax.legend()
    fig.tight_layout()
    written.append(out / "campaign_L.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    ratios = ratio_values(rows)["robust_over_icl"]
    if ratios:
        fig, ax = plt.subplots(figsize=(7, 4))
        positive = [v for v in ratios if v > 0]
        ax.hist([math.log10(v) for v in positive], bins=30)
        ax.set_xlabel("log10(L_robust / L_icl)")
        ax.set_ylabel("episodes")
        ax.set_title(f"{settings.scenario}: how much closer icl lets the state come ({len(positive)} episodes)")
        fig.tight_layout()
        written.append(out / "campaign_ratio.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written
