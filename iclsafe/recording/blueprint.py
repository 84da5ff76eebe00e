"""The layout a recording opens on."""

from __future__ import annotations

import rerun.blueprint as rrb


def default_blueprint(title: str) -> rrb.Blueprint:
    """Phase portrait with the safe-set boundary | barriers, certificate, estimates, inputs, filter."""
    trail = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    world = rrb.Spatial3DView(
        origin="/world",
        name=f"{title}: trajectory and safe set",
        eye_controls=rrb.EyeControls3D(position=(0.0, -0.01, 6.0), look_target=(0.0, 0.0, 0.0), eye_up=(0.0, 1.0, 0.0)),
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
