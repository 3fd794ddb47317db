"""Vehicle positions sampled from the recorded state segments (for visualization).

During the run a detailed replicate stores, per vehicle, one segment per state:
``(t0, t1, state, route, ax, ay, bx, by)``: from floor time ``t0`` to ``t1`` the vehicle moves
in a straight line from ``(ax, ay)`` to ``(bx, by)`` (metres; equal points when it stands).
The segments of a vehicle tile ``[0, T]``, so sampling needs no simulation events.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from swarmsim.vehicles.floor import BLOCKED

__all__ = ["POSITION_STATES", "sample_positions"]

#: ``positions.parquet`` states; a vehicle waiting at a full buffer is ``loaded``.
POSITION_STATES = ("idle", "loaded", "virtual", "empty", "broken")


def sample_positions(segments: Sequence[np.ndarray], times: np.ndarray) -> pd.DataFrame:
    """``time, vehicle, x, y, state, route`` for every vehicle at every time in ``times``.

    ``segments[v]`` is the ``(S, 8)`` segment array of vehicle ``v``, ordered by ``t0``.
    """
    times = np.asarray(times, dtype=float)
    parts_t, parts_v, parts_x, parts_y, parts_s, parts_r = [], [], [], [], [], []
    for vid, seg in enumerate(segments):
        if len(seg) == 0:
            continue
        t0, t1 = seg[:, 0], seg[:, 1]
        idx = np.clip(np.searchsorted(t0, times, side="right") - 1, 0, len(seg) - 1)
        span = t1[idx] - t0[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(span > 0, (times - t0[idx]) / span, 1.0)
        frac = np.clip(frac, 0.0, 1.0)
        s = seg[idx]
        parts_t.append(times)
        parts_v.append(np.full(len(times), vid, dtype=np.int32))
        parts_x.append(s[:, 4] + (s[:, 6] - s[:, 4]) * frac)
        parts_y.append(s[:, 5] + (s[:, 7] - s[:, 5]) * frac)
        state = s[:, 2].astype(np.int64)
        state[state == BLOCKED] = 1
        parts_s.append(state)
        parts_r.append(s[:, 3].astype(np.int32))

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.array([], dtype=dtype)

    frame = pd.DataFrame(
        {
            "time": cat(parts_t, np.float64),
            "vehicle": cat(parts_v, np.int32),
            "x": cat(parts_x, np.float64),
            "y": cat(parts_y, np.float64),
            "state": pd.Categorical.from_codes(cat(parts_s, np.int64), list(POSITION_STATES)),
            "route": cat(parts_r, np.int32),
        }
    )
    # Rows ordered by time, then vehicle, as a viewer reads them.
    return frame.sort_values(["time", "vehicle"], kind="stable", ignore_index=True)
