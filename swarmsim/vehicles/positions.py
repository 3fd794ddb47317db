"""Vehicle positions sampled from the recorded state segments (for visualization).

During the run a detailed replicate stores, per vehicle, one segment per state:
``(t0, t1, state, route, ax, ay, bx, by)``: from floor time ``t0`` to ``t1`` the vehicle moves
in a straight line from ``(ax, ay)`` to ``(bx, by)`` (metres; equal points when it stands).
The segments of a vehicle tile ``[0, T]``, so sampling needs no simulation events.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarmsim.vehicles.floor import BLOCKED, S_LOADED

if TYPE_CHECKING:  # pandas is imported where a frame is built
    import pandas as pd

__all__ = [
    "POSITION_STATES",
    "SEGMENT_COLUMNS",
    "PositionSamples",
    "sample_positions",
    "sample_segments",
    "segments_frame",
    "segments_from_frame",
]

#: ``positions.parquet`` states; a vehicle waiting at a full buffer is ``loaded``.
POSITION_STATES = ("idle", "loaded", "virtual", "empty", "broken")

#: ``segments.parquet`` columns after ``replicate``: one row per state segment.
SEGMENT_COLUMNS = ("vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by")


@dataclass(frozen=True)
class PositionSamples:
    """Every vehicle's position at every sample time, as dense arrays.

    ``times`` ``(S,)`` control steps, ascending; ``vehicles`` ``(V,)`` vehicle ids, ascending;
    ``x``, ``y`` ``(S, V)`` metres; ``state`` ``(S, V)`` codes into :data:`POSITION_STATES`;
    ``route`` ``(S, V)`` the route of the state segment (0 off the routes).
    """

    times: np.ndarray
    vehicles: np.ndarray
    x: np.ndarray
    y: np.ndarray
    state: np.ndarray
    route: np.ndarray


def sample_segments(segments: Sequence[np.ndarray], times: np.ndarray) -> PositionSamples:
    """Sample the state segments of every vehicle at ``times`` (control steps).

    ``segments[v]`` is the ``(S, 8)`` segment array of vehicle ``v``, ordered by ``t0``; a
    vehicle without segments is left out. At time ``t`` a vehicle is on its last segment with
    ``t0 <= t`` (its first one before that). Found without a loop over vehicles or times:
    each segment is written, as its index into all segments, at the first sample time it
    covers, and a running maximum down the time axis carries it to the later times (the
    indices of one vehicle grow with ``t0``).
    """
    times = np.sort(np.asarray(times, dtype=float))
    vids = np.array([v for v, seg in enumerate(segments) if len(seg)], dtype=np.int64)
    n_t, n_v = times.size, vids.size
    if n_v == 0 or n_t == 0:
        empty = np.empty((n_t, n_v))
        return PositionSamples(
            times, vids, empty, empty.copy(), empty.astype(np.int64), empty.astype(np.int32)
        )
    segs = [np.asarray(segments[v], dtype=float) for v in vids]
    counts = np.array([len(seg) for seg in segs], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    cols = np.concatenate(segs).T.copy()  # (8, S): one contiguous row per field
    t0, t1 = cols[0], cols[1]
    row = np.searchsorted(times, t0, side="left")  # first sample time with t >= t0
    col = np.repeat(np.arange(n_v), counts)
    seen = row < n_t
    idx = np.full((n_t, n_v), -1, dtype=np.int64)
    np.maximum.at(idx, (row[seen], col[seen]), np.flatnonzero(seen))
    np.maximum.accumulate(idx, axis=0, out=idx)
    np.maximum(idx, first[None, :], out=idx)  # before a vehicle's first segment: that one
    s0 = t0[idx]
    span = t1[idx] - s0
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(span > 0, (times[:, None] - s0) / span, 1.0)
    np.clip(frac, 0.0, 1.0, out=frac)
    state = cols[2][idx].astype(np.int64)
    state[state == BLOCKED] = S_LOADED  # waiting at a full buffer, still loaded
    ax, ay = cols[4][idx], cols[5][idx]
    return PositionSamples(
        times=times,
        vehicles=vids,
        x=ax + (cols[6][idx] - ax) * frac,
        y=ay + (cols[7][idx] - ay) * frac,
        state=state,
        route=cols[3][idx].astype(np.int32),
    )


def sample_positions(segments: Sequence[np.ndarray], times: np.ndarray) -> pd.DataFrame:
    """``time, vehicle, x, y, state, route`` for every vehicle at every time in ``times``.

    The rows of :func:`sample_segments`, ordered by time, then vehicle, as a viewer reads
    them; a vehicle without segments has no rows.
    """
    s = sample_segments(segments, times)
    n_t, n_v = s.x.shape
    return _frame(
        np.repeat(s.times, n_v),
        np.tile(s.vehicles, n_t).astype(np.int32),
        s.x.ravel(),
        s.y.ravel(),
        s.state.ravel(),
        s.route.ravel(),
    )


def _frame(time, vehicle, x, y, state, route) -> pd.DataFrame:
    import pandas as pd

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


def segments_frame(segments: Sequence[np.ndarray]) -> pd.DataFrame:
    """The state segments of every vehicle as rows :data:`SEGMENT_COLUMNS`, by vehicle, then
    ``t0``: ``t0``, ``t1`` control steps, ``state`` as in ``positions.parquet`` (waiting at
    a full buffer is ``loaded``), ``route`` 1-based (0 off the routes), ``a``, ``b`` metres.
    """
    import pandas as pd

    rows = [np.asarray(seg, dtype=float).reshape(-1, 8) for seg in segments]
    vehicle = np.repeat(np.arange(len(rows), dtype=np.int32), [len(r) for r in rows])
    cols = np.concatenate(rows).T if rows else np.empty((8, 0))
    state = cols[2].astype(np.int64)
    state[state == BLOCKED] = POSITION_STATES.index("loaded")
    return pd.DataFrame(
        {
            "vehicle": vehicle,
            "t0": cols[0],
            "t1": cols[1],
            "state": pd.Categorical.from_codes(state, list(POSITION_STATES)),
            "route": cols[3].astype(np.int32),
            **{name: cols[4 + k] for k, name in enumerate(("ax", "ay", "bx", "by"))},
        }
    )


def segments_from_frame(frame: pd.DataFrame) -> list[np.ndarray]:
    """The per-vehicle ``(S, 8)`` segment arrays of :func:`sample_segments` from
    :func:`segments_frame` rows of one replicate (the list is indexed by vehicle id; a
    vehicle without rows gets an empty array). State codes follow :data:`POSITION_STATES`,
    which agree with the simulator's own codes for those states."""
    import pandas as pd

    # a zero-length segment comes before the one starting with it (as the simulator wrote them)
    f = frame.sort_values(["vehicle", "t0", "t1"], kind="stable")
    vehicle = f["vehicle"].to_numpy(dtype=np.int64)
    state = pd.Categorical(f["state"].astype(str), categories=list(POSITION_STATES)).codes
    arr = np.column_stack(
        [
            f["t0"].to_numpy(dtype=float),
            f["t1"].to_numpy(dtype=float),
            state.astype(float),
            f["route"].to_numpy(dtype=float),
            *(f[c].to_numpy(dtype=float) for c in ("ax", "ay", "bx", "by")),
        ]
    )
    n = int(vehicle.max()) + 1 if vehicle.size else 0
    bounds = np.searchsorted(vehicle, np.arange(n + 1))
    return [arr[bounds[v] : bounds[v + 1]] for v in range(n)]
