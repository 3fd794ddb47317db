"""The default blueprint stored in every recording: floor, graph, time series, event log."""

from __future__ import annotations

import rerun.blueprint as rrb

from swarmsim.recording import paths
from swarmsim.recording.floor import FloorLayout

__all__ = ["default_blueprint"]


def default_blueprint(layout: FloorLayout | None = None) -> rrb.Blueprint:
    """Floor and graph on the left; buffers / routes / stability plots and the event log on
    the right; the time panel on ``sim_time``. With ``layout`` the floor view opens on the
    whole floor, with room for the PP frames and their labels."""
    bounds = None
    if layout is not None:
        margin = 2.0 * layout.half_side
        lo, hi = layout.pp_xy.min(axis=0) - margin, layout.pp_xy.max(axis=0) + margin
        bounds = rrb.VisualBounds2D(
            x_range=[float(lo[0]), float(hi[0])], y_range=[float(lo[1]), float(hi[1])]
        )
    floor = rrb.Spatial2DView(
        name="Floor", origin="/factory", contents=[f"{paths.FLOOR}/**"], visual_bounds=bounds
    )
    graph = rrb.GraphView(name="Topology", origin=paths.GRAPH)
    plots = rrb.Tabs(
        rrb.TimeSeriesView(name="Buffers", origin="/buffers"),
        rrb.TimeSeriesView(name="Routes", origin="/routes"),
        rrb.TimeSeriesView(name="Stability", origin="/stability"),
        active_tab=0,
    )
    log = rrb.TextLogView(name="Events", origin=paths.EVENTS)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(floor, graph, row_shares=[3, 2]),
            rrb.Vertical(plots, log, row_shares=[3, 1]),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=True,
    )
