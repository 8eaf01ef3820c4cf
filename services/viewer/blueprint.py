"""The viewer's layout: the 3-D NED scene and text log on the left, the paper's time series on the right.

One column of plots per vehicle (range vs wanted, AoA with +-15 deg guides, height vs wanted, x/y
localization error); the blueprint is rebuilt when a new vehicle appears.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from services.viewer.paths import WORLD, VehiclePaths


def plots_for(vehicle: str) -> rrb.Vertical:
    p = VehiclePaths(vehicle)
    return rrb.Vertical(
        rrb.TimeSeriesView(origin=p.range_root, name=f"{vehicle}: range vs wanted (m)"),
        rrb.TimeSeriesView(origin=p.aoa_root, name=f"{vehicle}: AoA (deg), +-15 deg guides"),
        rrb.TimeSeriesView(origin=p.height_root, name=f"{vehicle}: height vs wanted (m)"),
        rrb.TimeSeriesView(origin=p.error_root, name=f"{vehicle}: localization error x, y (m)"),
        name=vehicle,
    )


def make_blueprint(vehicles: list[str]) -> rrb.Blueprint:
    """The layout for these vehicles (at least one column even before any vehicle is seen)."""
    names = sorted(vehicles) or ["uav1"]
    plot_columns = [plots_for(v) for v in names]
    plots = plot_columns[0] if len(plot_columns) == 1 else rrb.Tabs(*plot_columns)
    left = rrb.Vertical(
        rrb.Spatial3DView(origin=WORLD, name="world (NED)"),
        rrb.TextLogView(origin="log", name="modes, commands, flight controller"),
        row_shares=[3, 1],
    )
    return rrb.Blueprint(rrb.Horizontal(left, plots, column_shares=[3, 2]), collapse_panels=False)
