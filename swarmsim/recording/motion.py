"""Positions of moving things at the recording's sample ticks.

The recording samples motion at ``samples_per_step`` ticks per control step,
``tau = k / samples_per_step`` for ``k = 0 .. T * samples_per_step``. Three sources:

* ``positions.parquet`` (vehicle level): resampled at the ticks. Between two samples of a
  vehicle on the same route in the same state the position is interpolated linearly (both
  samples lie on the route's segment, so every point between them does too); between two
  samples that differ the last one is held, so a vehicle never cuts a corner. When the
  trips are given too, they fill every tick between two samples (with positions sampled
  once a step a trip can begin, end, or turn back along its route in between): on a trip
  the vehicle is where the trip puts it, after it it waits at the next sample if that one
  is idle, else the rule above applies; it always applies next to a ``broken`` sample,
  since a breakdown stops a vehicle where the trips cannot tell.
* ``trips.parquet`` (vehicle level, when no positions are given): a vehicle on a trip moves
  at constant speed from its origin PP (at ``depart``) to its destination PP (at
  ``arrive``); between trips it waits, idle, at the PP where its last trip ended, and before
  its first trip at that trip's origin.
* the aggregate model's dispatches ``u_a`` (no vehicles): a unit dispatched at step ``t`` on a
  route with delay ``d`` leaves ``O^s`` in ``x(t+1)`` and first shows in ``I^d`` in
  ``x(t+d+1)`` (NOTES.md), so it is drawn moving from PP ``s`` at ``tau = t`` to PP ``d`` at
  ``tau = t+d+1`` and is visible strictly in between: at every integer step the points in
  transit plus the buffers account for all the material. A virtual ``-1`` is drawn the same
  way in the ``virtual`` colour (it is a negative unit on its way to ``I^d``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from swarmsim.recording.floor import FloorLayout
from swarmsim.recording.inputs import RecordingError
from swarmsim.recording.palette import STATE_CLASS

if TYPE_CHECKING:
    from swarmsim.vehicles.positions import PositionSamples

__all__ = [
    "ON_SAMPLE_TOL_M",
    "TransitPoints",
    "VehicleTracks",
    "check_tracks",
    "sample_ticks",
    "tick_steps",
    "tracks_from_positions",
    "tracks_from_samples",
    "tracks_from_segments",
    "tracks_from_trips",
    "transit_points",
]

#: Tolerance (steps) when matching a sample time to a tick: times such as ``k * 0.25``
#: computed in floating point must land on tick ``k``.
TICK_EPS = 1e-9

#: Largest distance (metres) at which a trip's position and a position sample count as the
#: same point: both are computed from the same PP coordinates, so they agree to ~1e-12 m
#: unless the trip and the sample disagree about where the vehicle is.
ON_SAMPLE_TOL_M = 1e-3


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
    uint16 class ids of :data:`~swarmsim.recording.palette.STATES`.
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
    """Vehicle tracks from the vehicle level's in-memory position samples (taken at the
    recording's ticks by :meth:`~swarmsim.vehicles.result.VehicleResult.position_samples`)."""
    # imported here: a recording of the aggregate model needs nothing of the vehicle level
    from swarmsim.vehicles.positions import POSITION_STATES

    lookup = np.array([STATE_CLASS[name] for name in POSITION_STATES], dtype=np.uint16)
    return VehicleTracks(
        ids=np.asarray(samples.vehicles),
        xy=np.stack([samples.x, samples.y], axis=-1).astype(np.float32),
        state=lookup[np.asarray(samples.state)],
    )


#: Steps by which one segment of a vehicle may start after or before the previous one ends
#: (the simulator writes them end to end, exactly; float rounding allowed).
SEGMENT_JOIN_TOLERANCE = 1e-9


def tracks_from_segments(frame: pd.DataFrame, ticks: np.ndarray) -> VehicleTracks:
    """Vehicle tracks at ``ticks`` from ``segments.parquet`` rows (one replicate): exact, as
    the vehicles' motion is piecewise linear between the segment ends."""
    from swarmsim.vehicles.positions import sample_segments, segments_from_frame

    _state_ids(frame["state"], "segments")  # an unknown state is an error, not a code -1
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
    if state.size and (state.min() < 0 or state.max() >= len(STATE_CLASS)):
        bad = state[(state < 0) | (state >= len(STATE_CLASS))][0]
        raise RecordingError(
            src, "vehicle_tracks.state", int(bad), f"class ids 0..{len(STATE_CLASS) - 1}"
        )
    return VehicleTracks(ids=ids, xy=xy.astype(np.float32), state=state.astype(np.uint16))


def _state_ids(values: pd.Series, source: str) -> np.ndarray:
    # factorize works on the categories of a categorical column: no per-row string work
    codes, uniques = pd.factorize(values)
    lookup = np.array([STATE_CLASS.get(str(u), -1) for u in uniques], dtype=np.int64)
    if (codes < 0).any() or (lookup < 0).any():
        bad = (
            values.iloc[int(np.flatnonzero(codes < 0)[0])]
            if (codes < 0).any()
            else uniques[lookup < 0][0]
        )
        raise RecordingError(source, "state", bad, f"one of {', '.join(STATE_CLASS)}")
    return lookup[codes].astype(np.uint16)


def _latest_index(vidx: np.ndarray, times: np.ndarray, n_vehicles: int, ticks: np.ndarray):
    """For rows sorted by (vehicle, time): the row of each vehicle's latest time <= tick.

    Returns ``(idx, before)``, both ``(S, V)``: ``idx`` the row (a vehicle's first row when
    the tick precedes all its rows) and ``before`` True in that case. Vectorized with one
    ``searchsorted`` on the key ``vehicle * span + time``.
    """
    t0 = min(float(times.min()), float(ticks.min()))
    span = max(float(times.max()), float(ticks.max())) - t0 + 2.0
    key = vidx * span + (times - t0)
    query = np.arange(n_vehicles)[None, :] * span + (ticks[:, None] - t0) + TICK_EPS
    idx = np.searchsorted(key, query, side="right") - 1
    first = np.searchsorted(vidx, np.arange(n_vehicles), side="left")
    before = idx < first[None, :]
    idx = np.where(before, first[None, :], idx)
    return idx, before


def _on_tick_grid(frame: pd.DataFrame, ticks: np.ndarray) -> VehicleTracks | None:
    """Fast path: rows in time-major order with every vehicle sampled at exactly the ticks
    (what the vehicle level writes with ``position_interval = 1 / samples_per_step``)."""
    n_ticks = ticks.size
    if len(frame) == 0 or len(frame) % n_ticks:
        return None
    n_veh = len(frame) // n_ticks
    times = frame["time"].to_numpy(dtype=float).reshape(n_ticks, n_veh)
    vehicles = frame["vehicle"].to_numpy().reshape(n_ticks, n_veh)
    if (
        not (np.abs(times - ticks[:, None]) <= TICK_EPS).all()
        or not (vehicles == vehicles[0]).all()
    ):
        return None
    order = np.argsort(vehicles[0], kind="stable")
    ids = vehicles[0][order]
    if np.unique(ids).size != n_veh:
        return None
    xy = np.stack(
        [frame["x"].to_numpy(dtype=np.float32), frame["y"].to_numpy(dtype=np.float32)], axis=-1
    )
    state = _state_ids(frame["state"], "positions").reshape(n_ticks, n_veh)
    return VehicleTracks(ids=ids, xy=xy.reshape(n_ticks, n_veh, 2)[:, order], state=state[:, order])


def tracks_from_positions(
    frame: pd.DataFrame,
    ticks: np.ndarray,
    trips: pd.DataFrame | None = None,
    layout: FloorLayout | None = None,
) -> VehicleTracks:
    """Resample ``positions.parquet`` rows (one replicate) at ``ticks``.

    With ``trips`` (``trips.parquet`` rows of the same replicate) and the floor ``layout``,
    the ticks between two samples that differ are filled from the trips (module docstring).
    """
    grid = _on_tick_grid(frame, ticks)
    if grid is not None:
        return grid
    ids, vidx = np.unique(frame["vehicle"].to_numpy(), return_inverse=True)
    times = frame["time"].to_numpy(dtype=float)
    order = np.lexsort((times, vidx))  # by vehicle, then time (numpy: much faster than pandas)
    vidx, times = vidx[order], times[order]
    xy = np.column_stack([frame["x"].to_numpy(dtype=float), frame["y"].to_numpy(dtype=float)])[
        order
    ]
    state = _state_ids(frame["state"], "positions")[order]
    route = frame["route"].to_numpy(dtype=np.int64)[order]
    idx, before = _latest_index(vidx, times, ids.size, ticks)
    nxt = np.minimum(idx + 1, times.size - 1)
    t = ticks[:, None]
    moving = (
        ~before
        & (nxt > idx)
        & (vidx[nxt] == vidx[idx])
        & (route[nxt] == route[idx])
        & (route[idx] != 0)
        & (state[nxt] == state[idx])
        & (times[nxt] > times[idx])
    )
    dt = np.where(moving, times[nxt] - times[idx], 1.0)
    frac = np.where(moving, np.clip((t - times[idx]) / dt, 0.0, 1.0), 0.0)
    pos = xy[idx] + frac[..., None] * (xy[nxt] - xy[idx])
    st = state[idx]
    if trips is not None and layout is not None:
        broken = STATE_CLASS["broken"]
        # Every tick strictly between two samples: even two samples on one route in one
        # state can hide a trip's end and the next trip's start back along the route.
        gap = (
            ~before
            & (nxt > idx)
            & (vidx[nxt] == vidx[idx])
            & (times[nxt] > t + TICK_EPS)
            & (state[idx] != broken)
            & (state[nxt] != broken)
        )
        if gap.any():
            samples = (times[idx], xy[idx], state[idx], times[nxt], xy[nxt], state[nxt])
            _fill_from_trips(pos, st, gap, ids, trips, ticks, layout, samples)
    return VehicleTracks(ids=ids, xy=pos.astype(np.float32), state=st)


def _fill_from_trips(
    pos: np.ndarray,
    state: np.ndarray,
    gap: np.ndarray,
    ids: np.ndarray,
    trips: pd.DataFrame,
    ticks: np.ndarray,
    layout: FloorLayout,
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Overwrite ``pos`` / ``state`` ``(S, V)`` at the ``gap`` ticks from the trips, in place.

    ``samples`` holds, for every tick, the time, position and state of the sample before
    it and of the one after it. The trips are used between two samples only where they
    agree with both: at each sample's time the trips put the vehicle at the sample's
    position, or both say it is idle (where it idles is the sample's: the vehicle level's
    aggregate mode returns an empty vehicle to its origin at once, which no trip records).
    So a trip lengthened by a breakdown, or one still under way at the end of the run,
    leaves the positions' own resampling in place; so does a vehicle without trips.
    """
    t0, xy0, st0, t1, xy1, st1 = samples
    ran = trips[(trips["kind"].astype(str) != "lost") & trips["arrive"].notna()]
    if ran.empty:
        return
    sample_times = np.unique(np.concatenate([t0[gap], t1[gap]]))
    at_tick = tracks_from_trips(ran, ticks, layout)
    at_sample = tracks_from_trips(ran, sample_times, layout)
    n_known = at_tick.ids.size
    col = np.minimum(np.searchsorted(at_tick.ids, ids), n_known - 1)
    known = at_tick.ids[col] == ids
    idle = STATE_CLASS["idle"]

    def at(times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        row = np.clip(np.searchsorted(sample_times, times), 0, sample_times.size - 1)
        return at_sample.xy[row, col[None, :]].astype(float), at_sample.state[row, col[None, :]]

    def same(trip_xy, trip_state, sample_xy, sample_state):
        close = np.linalg.norm(trip_xy - sample_xy, axis=-1) <= ON_SAMPLE_TOL_M
        return close | ((trip_state == idle) & (sample_state == idle))

    agrees = same(*at(t0), xy0, st0) & same(*at(t1), xy1, st1)
    use = gap & known[None, :] & agrees
    trip_xy = at_tick.xy[:, col].astype(float)
    trip_state = at_tick.state[:, col]
    on_trip = use & (trip_state != idle)
    pos[on_trip] = trip_xy[on_trip]
    state[on_trip] = trip_state[on_trip]
    # After its trip the vehicle waits where the idle sample that follows has it.
    waits = use & (trip_state == idle) & (st1 == idle)
    pos[waits] = xy1[waits]
    state[waits] = idle


def tracks_from_trips(trips: pd.DataFrame, ticks: np.ndarray, layout: FloorLayout) -> VehicleTracks:
    """Vehicle positions at ``ticks`` from ``trips.parquet`` rows (one replicate).

    Lost dispatches (``kind == "lost"``, no arrival) move nothing and are left out.
    """
    f = trips[(trips["kind"].astype(str) != "lost") & trips["arrive"].notna()]
    if f.empty:
        raise RecordingError("trips", "kind", "lost", "at least one trip that arrives (none found)")
    f = f.sort_values(["vehicle", "depart"], kind="stable")
    n_pp = layout.pp_xy.shape[0]
    ends = f[["origin", "destination"]].to_numpy(dtype=np.int64)
    bad = (ends < 1) | (ends > n_pp)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise RecordingError(
            "trips", ("origin", "destination")[c], int(ends[r, c]), f"a PP in 1..{n_pp}"
        )
    ids, vidx = np.unique(f["vehicle"].to_numpy(), return_inverse=True)
    depart = f["depart"].to_numpy(dtype=float)
    arrive = f["arrive"].to_numpy(dtype=float)
    state = _state_ids(f["kind"], "trips")
    o_xy = layout.pp_xy[ends[:, 0] - 1]
    d_xy = layout.pp_xy[ends[:, 1] - 1]
    idx, before = _latest_index(vidx, depart, ids.size, ticks)
    t = ticks[:, None]
    on_trip = ~before & (t <= arrive[idx] + TICK_EPS)
    duration = arrive[idx] - depart[idx]
    frac = np.where(
        duration > 0, np.clip((t - depart[idx]) / np.where(duration > 0, duration, 1.0), 0, 1), 1.0
    )
    frac = np.where(on_trip, frac, np.where(before, 0.0, 1.0))
    pos = o_xy[idx] + frac[..., None] * (d_xy[idx] - o_xy[idx])
    st = np.where(on_trip, state[idx], STATE_CLASS["idle"]).astype(np.uint16)
    return VehicleTracks(ids=ids, xy=pos.astype(np.float32), state=st)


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
