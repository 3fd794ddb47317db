"""Colours and class ids of the recording: vehicle states and stock fill.

Vehicle states are logged as small integer class ids; an ``AnnotationContext`` maps each id
to its name and colour, so the viewer shows a legend and the file stays small (2 bytes per
point instead of a 4-byte colour).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "NEGATIVE_RGB",
    "STATES",
    "STATE_CLASS",
    "STATE_RGB",
    "STOCK_EMPTY_RGB",
    "STOCK_FULL_RGB",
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
