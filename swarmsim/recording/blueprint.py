"""The default blueprint stored in every recording: floor, graph, time series, event log."""

from __future__ import annotations

import rerun.blueprint as rrb

from swarmsim.recording import paths

__all__ = ["default_blueprint"]


def default_blueprint() -> rrb.Blueprint:
    """Floor and graph on the left; buffers / routes / stability plots and the event log on
    the right; the time panel on ``sim_time``."""
    floor = rrb.Spatial2DView(name="Floor", origin="/factory", contents=[f"{paths.FLOOR}/**"])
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
