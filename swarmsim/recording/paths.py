"""Entity paths of a swarmsim recording (the layout users and tests rely on)."""

from __future__ import annotations

__all__ = [
    "EVENTS",
    "FLOOR",
    "FRAMES",
    "GRAPH",
    "ROUTES_FLOOR",
    "STABILITY_SPREAD",
    "STABILITY_V",
    "STOCK",
    "TRANSIT",
    "VEHICLES",
    "buffer_path",
    "route_path",
]

#: Factory graph (GraphNodes, GraphEdges), static; shown in the graph view.
GRAPH = "/factory/graph"
#: The floor, in metres with y up (a static y-flip transform, since 2-D views draw y down).
FLOOR = "/factory/floor"
#: PP frames (Boxes2D), static, labelled with the PP ids.
FRAMES = f"{FLOOR}/pps"
#: Stock bars (Boxes2D), two per PP (input left, output right), one row per step.
STOCK = f"{FLOOR}/stock"
#: Routes (LineStrips2D), static.
ROUTES_FLOOR = f"{FLOOR}/routes"
#: Vehicles (Points2D, vehicle level), class ids = states, labels = vehicle ids.
VEHICLES = f"{FLOOR}/vehicles"
#: Units in transit (Points2D, aggregate model).
TRANSIT = f"{FLOOR}/transit"
#: Spread and storage function (Scalars).
STABILITY_SPREAD = "/stability/spread"
STABILITY_V = "/stability/V"
#: Events (TextLog).
EVENTS = "/events"


def buffer_path(pp: int, buffer: str) -> str:
    """Scalar series of a buffer; ``pp`` is 1-based, ``buffer`` "input" or "output"."""
    return f"/buffers/pp{pp}/{buffer}"


def route_path(route: int) -> str:
    """Scalar series ``[u_c, realized, u_a]`` of a route; ``route`` is 1-based."""
    return f"/routes/r{route}"
