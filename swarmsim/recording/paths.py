"""Entity paths of a swarmsim recording (the layout users and tests rely on)."""

from __future__ import annotations

__all__ = [
    "EVENTS",
    "FLOOR",
    "FRAMES",
    "GRAPH",
    "ROUTES_FLOOR",
    "ROUTE_SIGNALS",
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


#: The route signals: one entity per signal, holding one series per route (route order), so
#: that a factory of many routes costs three entities rather than one per route.
ROUTE_SIGNALS = ("u_c", "realized", "u_a")


def route_path(signal: str) -> str:
    """Scalar series of one route signal (``u_c``, ``realized`` or ``u_a``) for every route."""
    if signal not in ROUTE_SIGNALS:
        raise ValueError(f"route signal {signal!r}: allowed are {', '.join(ROUTE_SIGNALS)}")
    return f"/routes/{signal}"
