"""Static figures of a run (matplotlib, the optional ``plots`` extra): the paper's Fig. 1 and Fig. 2."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .exceptions import ConfigurationError
from .recording.recorder import safe_set_outline

if TYPE_CHECKING:
    from .scenarios.scenario import RunResult, Scenario

MARKERS = ("o", "s", "^", "D", "v", "P")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigurationError(
            "figures need matplotlib, which is not installed; install the plots extra: pip install -e '.[plots]'"
        ) from None
    return plt


def phase_portrait(
    scenario: "Scenario", result: "RunResult", path: str | Path, *, until: float = 18.0,
    times: Sequence[float] = (), title: str | None = None,
) -> Path:
    """Fig. 1: desired and actual trajectories over the safe-set boundary, markers at ``times``.

    Args:
        scenario, result: What ran.
        path: PNG to write.
        until: Show the first ``until`` seconds (the paper shows 18 s).
        times: Times of interest [s], marked on both trajectories.
    """
    plt = _pyplot()
    trace, drawing = result.trace, scenario.drawing
    n = min(trace.steps, int(round(until / scenario.loop.dynamics.dt)))
    pts = trace.points[:n, drawing.points_slice]
    ref = trace.reference[:n, :2]
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    first = True
    for bset in scenario.loop.barrier_sets:
        for runs in safe_set_outline(bset, drawing.lower, drawing.upper).values():
            for r in runs:
                ax.plot(r[:, 0], r[:, 1], color="tab:orange", lw=1.0, label="safe-set boundary" if first else None)
                first = False
    ax.plot(ref[:, 0], ref[:, 1], "--", color="tab:green", lw=1.0, label="desired $x_d$")
    ax.plot(pts[:, 0], pts[:, 1], color="tab:blue", lw=1.2, label="actual $x$")
    dt = scenario.loop.dynamics.dt
    for i, t in enumerate(times):
        k = int(round(t / dt))
        if k < n:
            m = MARKERS[i % len(MARKERS)]
            ax.plot(*ref[k], m, color="tab:green", ms=7, mfc="none")
            ax.plot(*pts[k], m, color="tab:blue", ms=7, label=f"t = {t:g} s")
    ax.set_xlim(drawing.lower[0], drawing.upper[0])
    ax.set_ylim(drawing.lower[1], drawing.upper[1])
    ax.set_aspect("equal")
    ax.set_xlabel(f"${drawing.axis_names[0]}$")
    ax.set_ylabel(f"${drawing.axis_names[1]}$")
    ax.set_title(title or f"{scenario.name} [{scenario.mode.value}]: first {until:g} s")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def time_series(
    scenario: "Scenario", result: "RunResult", path: str | Path, *, times: Sequence[float] = (), title: str | None = None,
) -> Path:
    """Fig. 2: (a) ``u*`` vs ``u_nom``, (b) ``||theta_tilde||`` and ``theta_UB`` (log), (c) the ``B_i``."""
    plt = _pyplot()
    trace = result.trace
    n = trace.steps
    t = trace.time[:n]
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    names = trace.names.get("inputs", ())
    for j in range(trace.u.shape[1]):
        line = axes[0].plot(t, trace.u[:n, j], lw=1.0, label=f"$u^*_{j + 1}$")[0]
        axes[0].plot(t, trace.u_nom[:n, j], ":", lw=1.0, color=line.get_color(), label=f"$u_{{nom,{j + 1}}}$")
    axes[0].set_ylabel("input")
    axes[0].legend(ncol=2 * max(len(names), 1), fontsize=8, loc="upper left")
    error = trace.theta_error(scenario.theta_true)
    axes[1].semilogy(t, error, lw=1.2, label=r"$\|\tilde\theta\|$")
    axes[1].semilogy(t, trace.theta_ub[:n], "--", lw=1.2, label=r"$\tilde\theta_{UB}$")
    axes[1].set_ylabel("estimation error")
    axes[1].legend(fontsize=8)
    for j, name in enumerate(trace.names.get("barriers", ())):
        axes[2].plot(t, trace.h[:n, j], lw=1.0, label=name)
    axes[2].axhline(0.0, color="k", lw=0.6)
    lo = float(np.percentile(trace.h[:n].max(axis=1), 1))
    axes[2].set_ylim(min(lo, -0.5), 0.25 * abs(min(lo, -0.5)))
    axes[2].set_ylabel("barrier $B_i$ (<= 0 safe)")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8, ncol=3)
    for ax in axes:
        for tt in times:
            ax.axvline(tt, color="0.5", lw=0.6, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_title(title or f"{scenario.name} [{scenario.mode.value}]")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def compare_modes(results: "dict[str, RunResult]", path: str | Path, *, times: Sequence[float] = (), title: str = "") -> Path:
    """``max_i h_i`` over time for several modes of one scenario, and their certificates."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    for mode, result in results.items():
        trace = result.trace
        t = trace.time[: trace.steps]
        axes[0].plot(t, trace.max_barrier(), lw=1.0, label=mode)
        axes[1].semilogy(t, trace.theta_ub[: trace.steps], lw=1.0, label=f"{mode}: theta_UB")
    axes[0].axhline(0.0, color="k", lw=0.6)
    axes[0].set_ylim(-2.0, 0.2)
    axes[0].set_ylabel("max$_i$ $B_i$")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel(r"$\tilde\theta_{UB}$")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(fontsize=8)
    for ax in axes:
        for tt in times:
            ax.axvline(tt, color="0.5", lw=0.6, ls="--")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
