"""How the recording draws the factory floor: geometry, vehicle states and colours.

The floor uses the factory's layout (``Factory.positions``, metres) unchanged, so recorded
positions equal those of ``positions.parquet``. rerun's 2-D views draw y downwards, so the
floor appears mirrored top-to-bottom against a y-up plot of the layout; the graph view uses
the same orientation, and the stock bars grow upwards on screen. A route
``s -> d`` is the straight segment from PP ``s`` to PP ``d``; a vehicle at a PP sits at the
PP's position. Each PP is drawn as a square frame holding two bars, its input buffer on the
left and its output buffer on the right, whose height and colour follow the stock.

Vehicle states are logged as small integer class ids; an ``AnnotationContext`` maps each id
to its name and colour, so the viewer shows a legend and the file stays small (2 bytes per
point instead of a 4-byte colour).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmsim.factory.factory import Factory

__all__ = [
    "GRAPH_EXTENT_POINTS",
    "NEGATIVE_RGB",
    "STATES",
    "STATE_CLASS",
    "STATE_RGB",
    "STOCK_EMPTY_RGB",
    "STOCK_FULL_RGB",
    "FloorLayout",
    "stock_bars",
    "stock_colors",
]

#: Vehicle states in class-id order (``positions.parquet`` column ``state``). The aggregate
#: model's units in transit use ``loaded`` (+1) and ``virtual`` (-1).
STATES = ("idle", "loaded", "virtual", "empty", "broken")

#: Class id of each state.
STATE_CLASS = {name: k for k, name in enumerate(STATES)}

#: RGB colour of each state: grey idle, green loaded (+1), orange virtual (-1), blue empty,
#: red broken.
STATE_RGB = {
    "idle": (150, 150, 150),
    "loaded": (40, 160, 70),
    "virtual": (235, 130, 20),
    "empty": (60, 120, 220),
    "broken": (215, 35, 35),
}

#: Stock fill colours: light for an empty buffer, dark blue for a full one (at the run's
#: largest level); negative stock (allowed in the aggregate model) is drawn in red.
STOCK_EMPTY_RGB = (190, 215, 240)
STOCK_FULL_RGB = (20, 60, 150)
NEGATIVE_RGB = (200, 50, 50)


#: Width of the graph view's layout, in UI points (GraphView coordinates are UI points;
#: layouts in metres would put the nodes on top of each other).
GRAPH_EXTENT_POINTS = 400.0

#: A PP frame's half side as a fraction of the distance to the nearest other PP.
_FRAME_FRACTION = 0.2

#: Half side (metres) used when all PPs sit at one point.
_FALLBACK_HALF_SIDE = 1.0

#: Up to this many PPs the nearest distance is found by brute force with numpy; above it
#: with a k-d tree. scipy.spatial is imported only then: it costs 0.1-0.2 s to import, a
#: fifth of what a recording adds to a 1,000-vehicle run.
_BRUTE_FORCE_MAX_PP = 2000

#: Rows of the pairwise-distance block computed at once (bounds memory at ~16 MB for 2,000 PPs).
_CHUNK_ROWS = 512


def _nearest_positive_distance(xy: np.ndarray) -> float | None:
    """Smallest distance (metres) between two PPs at different points; None if there is none."""
    n = xy.shape[0]
    if n < 2:
        return None
    if n > _BRUTE_FORCE_MAX_PP:
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(xy).query(xy, k=2)
        positive = dist[:, 1][dist[:, 1] > 0]
        return float(positive.min()) if positive.size else None
    best = np.inf
    for lo in range(0, n, _CHUNK_ROWS):
        d = np.linalg.norm(xy[lo : lo + _CHUNK_ROWS, None, :] - xy[None, :, :], axis=2)
        d = d[d > 0]
        if d.size:
            best = min(best, float(d.min()))
    return best if np.isfinite(best) else None


@dataclass(frozen=True)
class FloorLayout:
    """Where things are drawn, in metres on the floor.

    Attributes
    ----------
    pp_xy:
        ``(N, 2)`` PP positions.
    segments:
        ``(M, 2, 2)`` route segments ``[[x_s, y_s], [x_d, y_d]]``, in route order.
    half_side:
        Half side of a PP frame (metres).
    graph_xy:
        ``(N, 2)`` node positions for the graph view, in UI points (y down, as the floor).
    """

    pp_xy: np.ndarray
    segments: np.ndarray
    half_side: float
    graph_xy: np.ndarray

    @classmethod
    def from_factory(cls, factory: Factory) -> FloorLayout:
        xy = np.asarray(factory.positions, dtype=float)
        segments = np.stack([xy[factory.route_source], xy[factory.route_dest]], axis=1)
        nearest = _nearest_positive_distance(xy)
        half = _FALLBACK_HALF_SIDE if nearest is None else _FRAME_FRACTION * nearest
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        extent = float((hi - lo).max())
        scale = GRAPH_EXTENT_POINTS / extent if extent > 0 else 1.0
        centre = (lo + hi) / 2
        graph_xy = (xy - centre) * scale
        return cls(pp_xy=xy, segments=segments, half_side=half, graph_xy=graph_xy)

    @property
    def vehicle_radius(self) -> float:
        """Radius of a vehicle point (metres)."""
        return 0.25 * self.half_side

    def frame_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres ``(N, 2)`` and half sizes ``(N, 2)`` of the PP frames."""
        n = self.pp_xy.shape[0]
        return self.pp_xy.copy(), np.full((n, 2), self.half_side)


def stock_bars(
    layout: FloorLayout, levels: np.ndarray, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half sizes of the stock bars, each ``(S, 2N, 2)``.

    ``levels`` is ``(S, 2N)`` in the stacked order ``[x_I^1, x_O^1, ...]`` (units of
    material); a bar is full at ``scale`` units. A bar stands on the bottom edge of its PP's
    frame as seen on screen (the larger y, since the view draws y downwards) and grows
    upwards; a negative stock hangs below that edge, so it is visible at a glance.
    """
    levels = np.asarray(levels, dtype=float)
    s, nb = levels.shape
    a = layout.half_side
    # x offset of the input (left) and output (right) bar from the PP centre.
    offset = np.tile(np.array([-a / 2, a / 2]), nb // 2)
    base_x = np.repeat(layout.pp_xy[:, 0], 2) + offset
    bottom = np.repeat(layout.pp_xy[:, 1], 2) + a
    height = (
        2 * a * np.clip(np.abs(levels) / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(levels)
    )
    centre_y = np.where(levels >= 0, bottom - height / 2, bottom + height / 2)
    centres = np.empty((s, nb, 2))
    centres[..., 0] = base_x
    centres[..., 1] = centre_y
    halves = np.empty((s, nb, 2))
    halves[..., 0] = 0.4 * a
    halves[..., 1] = height / 2
    return centres, halves


def stock_colors(levels: np.ndarray, scale: float) -> np.ndarray:
    """Packed RGBA (``uint32``, 0xRRGGBBAA) fill colour of each stock level.

    ``levels`` in units of material (any shape); ``scale`` is the level drawn as a full box.
    """
    lv = np.asarray(levels, dtype=float)
    frac = np.clip(lv / scale, 0.0, 1.0) if scale > 0 else np.zeros_like(lv)
    lo = np.asarray(STOCK_EMPTY_RGB, dtype=float)
    hi = np.asarray(STOCK_FULL_RGB, dtype=float)
    rgb = lo + frac[..., None] * (hi - lo)
    rgb = np.where((lv < 0)[..., None], np.asarray(NEGATIVE_RGB, dtype=float), rgb)
    rgb = np.rint(rgb).astype(np.uint32)
    return (rgb[..., 0] << 24) | (rgb[..., 1] << 16) | (rgb[..., 2] << 8) | np.uint32(0xE6)
