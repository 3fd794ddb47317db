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
    Rows are ordered by time, then vehicle, as a viewer reads them; a vehicle without
    segments has no rows. One ``searchsorted`` serves every vehicle: segment start times and
    query times are both keyed ``rank * scale + t`` (``scale`` above every time), so the
    segments of all vehicles form one sorted array and no Python loop runs per vehicle.
    """
    times = np.sort(np.asarray(times, dtype=float))
    vids = np.array([v for v, seg in enumerate(segments) if len(seg)], dtype=np.int64)
    if vids.size == 0 or times.size == 0:
        return _frame(
            *(np.array([], dtype=d) for d in (float, np.int32, float, float, np.int64, np.int32))
        )
    segs = [np.asarray(segments[v], dtype=float) for v in vids]
    counts = np.array([len(seg) for seg in segs], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    cols = np.concatenate(segs).T.copy()  # (8, S): one contiguous row per field
    t0, t1 = cols[0], cols[1]
    scale = float(np.ceil(max(times.max(), t0.max(), t1.max()) + 1.0))
    n_v = len(vids)
    seg_key = np.repeat(np.arange(n_v, dtype=float) * scale, counts) + t0
    q_rank = np.tile(np.arange(n_v), len(times))
    q_time = np.repeat(times, n_v)
    idx = np.searchsorted(seg_key, np.tile(np.arange(n_v) * scale, len(times)) + q_time, "right")
    idx -= 1
    lo = starts[q_rank]
    np.clip(idx, lo, lo + counts[q_rank] - 1, out=idx)
    s0 = t0[idx]
    span = t1[idx] - s0
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(span > 0, (q_time - s0) / span, 1.0)
    np.clip(frac, 0.0, 1.0, out=frac)
    state = cols[2][idx].astype(np.int64)
    state[state == BLOCKED] = 1
    ax, ay = cols[4][idx], cols[5][idx]
    return _frame(
        q_time,
        vids[q_rank].astype(np.int32),
        ax + (cols[6][idx] - ax) * frac,
        ay + (cols[7][idx] - ay) * frac,
        state,
        cols[3][idx].astype(np.int32),
    )


def _frame(time, vehicle, x, y, state, route) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "time": time,
            "vehicle": vehicle,
            "x": x,
            "y": y,
            "state": pd.Categorical.from_codes(state, list(POSITION_STATES)),
            "route": route,
        }
    )
