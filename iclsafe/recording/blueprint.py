"""The layout a recording opens on."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import rerun.blueprint as rrb

if TYPE_CHECKING:
    from .drawing import Drawing


def default_blueprint(title: str, drawing: "Drawing") -> rrb.Blueprint:
    """World view (model, trail, safe set) | barriers, certificate, estimates, inputs, filter.

    The world camera looks straight at the drawing plane (from above for ``xy``,
    from ``-y`` for ``xz``), so the trail reads as the paper's phase portrait.
    """
    trail = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    center2 = 0.5 * (drawing.lower + drawing.upper)
    span = float(np.max(drawing.upper - drawing.lower))
    target = drawing.embed(center2[None])[0]
    a0, a1 = ("xyz".index(a) for a in drawing.plane)
    out = np.zeros(3)
    out[3 - a0 - a1] = 1.0
    if drawing.plane == "xz":
        out = -out  # look from -y, with z up
    up = np.zeros(3)
    up[a1] = 1.0
    world = rrb.Spatial3DView(
        origin="/world",
        name=f"{title}: trajectory and safe set",
        eye_controls=rrb.EyeControls3D(position=tuple(target + 2.2 * span * out), look_target=tuple(target), eye_up=tuple(up)),
        time_ranges=[trail],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            world,
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/barriers/h", name="barriers h_i (<= 0 is safe)"),
                rrb.TimeSeriesView(origin="/estimate/log10_bound", name="log10 ||theta_tilde|| and log10 theta_UB"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="/barriers/psi", name="psi_i"),
                    rrb.TimeSeriesView(origin="/estimate/theta", name="theta_hat vs theta_true"),
                    rrb.TimeSeriesView(origin="/control", name="u_nom vs u"),
                    rrb.TimeSeriesView(origin="/filter", name="filter"),
                    rrb.TimeSeriesView(origin="/estimate/lambda_min", name="lambda_min"),
                ),
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=False,
    )
