"""Positions of moving things at the recording's sample ticks.

The recording samples motion at ``samples_per_step`` ticks per control step,
``tau = k / samples_per_step`` for ``k = 0 .. T * samples_per_step``. Two kinds of points:

* vehicles (vehicle level): sampled at the ticks from their state segments
  (``segments.parquet``, or the run's result in memory), which are exact, since a vehicle's
  motion is linear within a segment;
* units in transit (aggregate model), from the dispatches ``u_a``: a unit dispatched at step
  ``t`` on a route with delay ``d`` leaves ``O^s`` in ``x(t+1)`` and first shows in ``I^d``
  in ``x(t+d+1)`` (docs/theory.md), so it is drawn moving from PP ``s`` at ``tau = t`` to PP
  ``d`` at ``tau = t+d+1`` and is visible strictly in between: at every integer step the
  points in transit plus the buffers account for all the material. A virtual ``-1`` is drawn
  the same way in the ``virtual`` colour (a negative unit on its way to ``I^d``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from swarmsim.recording.floor import STATE_CLASS, STATES, FloorLayout
from swarmsim.recording.inputs import RecordingError

if TYPE_CHECKING:
    from swarmsim.vehicles.positions import PositionSamples

__all__ = [
    "TransitPoints",
    "VehicleTracks",
    "check_tracks",
    "sample_ticks",
    "tick_steps",
    "tracks_from_samples",
    "tracks_from_segments",
    "transit_points",
]

#: Tolerance (steps) when matching a time to a tick: times such as ``k * 0.25`` computed in
#: floating point must land on tick ``k``.
TICK_EPS = 1e-9

#: Steps by which one segment of a vehicle may start after or before the previous one ends
#: (the simulator writes them end to end, exactly; float rounding allowed).
SEGMENT_JOIN_TOLERANCE = 1e-9


def sample_ticks(steps: int, samples_per_step: int) -> np.ndarray:
    """``(T * samples_per_step + 1,)`` sample times in control steps, from 0 to ``steps``."""
    return np.arange(steps * samples_per_step + 1, dtype=float) / samples_per_step


def tick_steps(ticks: np.ndarray) -> np.ndarray:
    """The ``step`` timeline value of each tick: ``ceil(tau)``.

    A sample inside step ``s``'s motion, ``s - 1 < tau <= s``, carries ``step = s``; the last
    of them is ``tau = s`` itself, so on the ``step`` timeline the viewer shows the positions
    at exactly the state ``x(s)`` the buffer series show.
    """
    return np.ceil(np.asarray(ticks) - TICK_EPS).astype(np.int64)


@dataclass(frozen=True)
class VehicleTracks:
    """Vehicle positions at the ticks.

    ``ids`` ``(V,)`` vehicle ids; ``xy`` ``(S, V, 2)`` float32 metres; ``state`` ``(S, V)``
    uint16 class ids of :data:`~swarmsim.recording.floor.STATES`.
    """

    ids: np.ndarray
    xy: np.ndarray
    state: np.ndarray


@dataclass(frozen=True)
class TransitPoints:
    """Units in transit (aggregate model), ragged over the ticks.

    ``xy`` ``(P, 2)`` float32 metres and ``state`` ``(P,)`` uint16 class ids, ordered by tick;
    ``lengths`` ``(S,)`` the number of points at each tick.
    """

    xy: np.ndarray
    state: np.ndarray
    lengths: np.ndarray


def tracks_from_samples(samples: PositionSamples) -> VehicleTracks:
    """Vehicle tracks from the vehicle level's position samples (taken at the recording's
    ticks, e.g. by :meth:`~swarmsim.vehicles.result.VehicleResult.position_samples`)."""
    # imported here: a recording of the aggregate model needs nothing of the vehicle level
    from swarmsim.vehicles.positions import POSITION_STATES

    lookup = np.array([STATE_CLASS[name] for name in POSITION_STATES], dtype=np.uint16)
    return VehicleTracks(
        ids=np.asarray(samples.vehicles),
        xy=np.stack([samples.x, samples.y], axis=-1).astype(np.float32),
        state=lookup[np.asarray(samples.state)],
    )


def tracks_from_segments(frame: pd.DataFrame, ticks: np.ndarray) -> VehicleTracks:
    """Vehicle tracks at ``ticks`` from ``segments.parquet`` rows (one replicate), after
    checking that every vehicle's segments are finite, known and join end to end."""
    from swarmsim.vehicles.positions import sample_segments, segments_from_frame

    state = frame["state"].astype(str)
    if not state.isin(STATES).all():  # an unknown state is an error, not a code -1
        raise RecordingError(
            "segments", "state", state[~state.isin(STATES)].iloc[0], f"one of {', '.join(STATES)}"
        )
    for col in ("t0", "t1", "ax", "ay", "bx", "by"):
        values = frame[col].to_numpy(dtype=float)
        if not np.isfinite(values).all():
            raise RecordingError("segments", col, values[~np.isfinite(values)][0], "finite")
    vehicle = frame["vehicle"].to_numpy()
    if len(frame) and vehicle.min() < 0:
        raise RecordingError("segments", "vehicle", int(vehicle.min()), "ids >= 0")
    segments = segments_from_frame(frame)
    for seg in segments:  # a backward or broken track would be drawn as jumps, silently
        if len(seg) and (seg[:, 1] < seg[:, 0]).any():
            raise RecordingError("segments", "t1", float(seg[seg[:, 1] < seg[:, 0], 1][0]), ">= t0")
        gap = np.abs(seg[1:, 0] - seg[:-1, 1]) > SEGMENT_JOIN_TOLERANCE
        if gap.any():
            k = int(np.flatnonzero(gap)[0]) + 1
            raise RecordingError(
                "segments", "t0", float(seg[k, 0]), f"t1 of the segment before ({seg[k - 1, 1]})"
            )
    return tracks_from_samples(sample_segments(segments, ticks))


def check_tracks(tracks: object, ticks: np.ndarray) -> VehicleTracks:
    """``tracks`` if it is a :class:`VehicleTracks` sampled at ``ticks``: ``(S, V)`` states
    and ``(S, V, 2)`` finite positions for ``S = len(ticks)``, unique ids, known states."""
    src = "record_run"
    if not isinstance(tracks, VehicleTracks):
        raise RecordingError(src, "vehicle_tracks", type(tracks).__name__, "a VehicleTracks")
    ids, xy, state = np.asarray(tracks.ids), np.asarray(tracks.xy), np.asarray(tracks.state)
    want = (ticks.size, ids.size)
    if ids.ndim != 1 or np.unique(ids).size != ids.size:
        raise RecordingError(src, "vehicle_tracks.ids", ids.tolist()[:10], "unique vehicle ids")
    if state.shape != want or xy.shape != (*want, 2):
        raise RecordingError(
            src,
            "vehicle_tracks.xy.shape",
            xy.shape,
            f"{(*want, 2)} with state {want}: one row per tick ({ticks.size}), one column "
            "per vehicle",
        )
    if not np.isfinite(xy).all():
        raise RecordingError(src, "vehicle_tracks.xy", xy[~np.isfinite(xy)][0], "finite metres")
    if state.size and (state.min() < 0 or state.max() >= len(STATES)):
        bad = state[(state < 0) | (state >= len(STATES))][0]
        raise RecordingError(
            src, "vehicle_tracks.state", int(bad), f"class ids 0..{len(STATES) - 1}"
        )
    return VehicleTracks(ids=ids, xy=xy.astype(np.float32), state=state.astype(np.uint16))


def transit_points(
    u_a: np.ndarray,
    delays: np.ndarray,
    ticks: np.ndarray,
    samples_per_step: int,
    layout: FloorLayout,
) -> TransitPoints:
    """Units in transit of the aggregate model at ``ticks``.

    ``u_a`` is ``(T, M)`` units dispatched per step and route (rounded to whole units; the
    sign gives loaded ``+1`` or virtual ``-1``); ``delays`` ``(M,)`` steps.
    """
    u = np.rint(np.asarray(u_a, dtype=float)).astype(np.int64)
    t, k = np.nonzero(u)
    units = u[t, k]
    count = np.abs(units)  # a dispatch of n units is drawn as n points on top of each other
    t, k, sign = np.repeat(t, count), np.repeat(k, count), np.repeat(np.sign(units), count)
    d = np.asarray(delays, dtype=np.int64)[k]
    sps = samples_per_step
    first = t * sps + 1  # first tick strictly after the dispatch
    n_vis = (d + 1) * sps - 1  # ticks strictly between departure and arrival
    n_vis = np.clip(np.minimum(n_vis, ticks.size - first), 0, None)
    offsets = np.repeat(np.cumsum(n_vis) - n_vis, n_vis)
    unit = np.repeat(np.arange(t.size), n_vis)
    tick = first[unit] + (np.arange(unit.size) - offsets)
    frac = (ticks[tick] - t[unit]) / (d[unit] + 1)
    seg = layout.segments[k[unit]]
    xy = seg[:, 0] + frac[:, None] * (seg[:, 1] - seg[:, 0])
    cls = np.where(sign[unit] > 0, STATE_CLASS["loaded"], STATE_CLASS["virtual"]).astype(np.uint16)
    order = np.argsort(tick, kind="stable")
    lengths = np.bincount(tick, minlength=ticks.size)
    return TransitPoints(xy=xy[order].astype(np.float32), state=cls[order], lengths=lengths)
