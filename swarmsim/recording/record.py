"""``record_run``: one replicate of a run as a rerun recording (.rrd), columnar.

Everything is prepared as numpy arrays first (so bad input fails before a file is opened),
then sent with a handful of ``send_columns`` calls: one per entity for the whole run. The
file is written to a temporary name beside the target and renamed over it once the stream
is closed, so a failed recording leaves no half-written .rrd. No viewer is started and no
port is opened unless ``spawn=True``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pandas as pd
import rerun as rr

from swarmsim.factory.factory import Factory
from swarmsim.io import atomic_path
from swarmsim.recording import series as _series
from swarmsim.recording.blueprint import default_blueprint
from swarmsim.recording.emit import Plan, log_floor, log_series, log_static
from swarmsim.recording.events import event_rows, lost_dispatch_events
from swarmsim.recording.inputs import (
    EVENT_COLUMNS,
    POSITION_COLUMNS,
    ROUTE_COLUMNS,
    SEGMENT_COLUMNS,
    TRIP_COLUMNS,
    RecordingError,
    check_frame,
    check_levels,
    check_rrd_target,
    check_series,
)
from swarmsim.recording.motion import (
    VehicleTracks,
    check_tracks,
    sample_ticks,
    tracks_from_positions,
    tracks_from_segments,
    tracks_from_trips,
    transit_points,
)
from swarmsim.recording.series import route_arrays

__all__ = ["APPLICATION_ID", "record_run"]

#: rerun application id of swarmsim recordings.
APPLICATION_ID = "swarmsim"


def record_run(
    rrd_path: str | os.PathLike,
    *,
    factory: Factory,
    levels: np.ndarray,
    steps: int,
    routes_frame: pd.DataFrame | None = None,
    positions_frame: pd.DataFrame | None = None,
    trips_frame: pd.DataFrame | None = None,
    events_frame: pd.DataFrame | None = None,
    vehicle_tracks: VehicleTracks | None = None,
    segments_frame: pd.DataFrame | None = None,
    storage: np.ndarray | None = None,
    spread: np.ndarray | None = None,
    samples_per_step: int = 4,
    spawn: bool = False,
    delays: np.ndarray | None = None,
    step_seconds: float = 1.0,
    name: str | None = None,
) -> Path:
    """Record one replicate of a run to ``rrd_path`` and return the path.

    Parameters
    ----------
    factory:
        The factory that was run (layout in metres, routes in route order).
    levels:
        ``(T+1, 2N)`` stock levels at steps ``0..T``, stacked ``[x_I^1, x_O^1, ...]``
        (units of material), i.e. one replicate of ``trajectories.parquet``.
    steps:
        Number of control steps ``T``.
    routes_frame:
        ``routes.parquet`` rows of this replicate (``step`` 0..T-1, ``route`` 1-based,
        ``u_c``, ``u_a``): plotted per route; without vehicles, its ``u_a`` also gives the
        units in transit drawn on the floor.
    positions_frame, trips_frame:
        Vehicle level: ``positions.parquet`` / ``trips.parquet`` rows of this replicate.
        Vehicles are drawn from the positions when given (with the trips filling the ticks
        between position samples coarser than the ticks, see
        :mod:`swarmsim.recording.motion`), else from the trips. Lost dispatches in the
        trips become events unless ``events_frame`` lists them already.
    events_frame:
        ``events.parquet`` rows (``time`` in steps, ``kind``, ``text``): the event log.
    vehicle_tracks:
        Vehicle level: positions already sampled at the recording's ``T * samples_per_step
        + 1`` ticks (:func:`~swarmsim.recording.motion.tracks_from_samples`); drawn instead
        of ``positions_frame`` / ``trips_frame`` (the trips still give lost dispatches).
    segments_frame:
        Vehicle level: ``segments.parquet`` rows of this replicate, every vehicle's state
        segments; sampled exactly at the ticks and drawn instead of ``positions_frame`` /
        ``trips_frame`` (what ``swarmsim run --rerun`` draws, from a file).
    storage, spread:
        ``(T+1,)`` storage function V and spread; computed from ``levels`` when None
        (``V = 0.5 * sum_j (x_j - mean x)^2``, spread = population std of the 2N levels).
    samples_per_step:
        Position samples per control step for moving points (>= 1; default 4).
    spawn:
        After writing the file, open it in a rerun viewer (a separate process).
    delays:
        ``(M,)`` transport delay per route (steps) for the units in transit of the aggregate
        model; default ``factory.route_delays``. With delays drawn per trip the recording
        can only use one delay per route (e.g. the nominal one).
    step_seconds:
        Seconds of ``sim_time`` per control step (default 1).
    name:
        Recording name shown in the viewer (default the factory's name).

    The recording has the timelines ``step`` (sequence) and ``sim_time`` (duration). A
    moving point sampled at time ``tau`` (steps) is logged at ``step = ceil(tau)``, so on the
    ``step`` timeline the viewer shows positions at exactly ``x(step)``.
    """
    target = check_rrd_target(rrd_path, "record_run", "rrd_path")
    levels, steps = check_levels(levels, steps, factory.n_buffers)
    if (
        isinstance(samples_per_step, bool)
        or not isinstance(samples_per_step, int | np.integer)
        or samples_per_step < 1
    ):
        raise RecordingError("record_run", "samples_per_step", samples_per_step, "an integer >= 1")
    if not (np.isfinite(step_seconds) and step_seconds > 0):
        raise RecordingError(
            "record_run", "step_seconds", step_seconds, "a positive number of seconds"
        )
    sps = int(samples_per_step)
    plan = Plan(factory, levels, steps, sps, float(step_seconds))
    # The keyword names shadow the series functions, hence the module prefix.
    plan.stability = (
        check_series("spread", _series.spread(levels) if spread is None else spread, steps + 1),
        check_series("storage", _series.storage(levels) if storage is None else storage, steps + 1),
    )
    if routes_frame is not None:
        frame = check_frame(routes_frame, "routes", ROUTE_COLUMNS)
        plan.u_c, plan.u_a = route_arrays(frame, steps, factory.n_routes)
    ticks = sample_ticks(steps, sps)
    if vehicle_tracks is not None:
        plan.tracks = check_tracks(vehicle_tracks, ticks)
    elif segments_frame is not None and len(segments_frame):
        plan.tracks = tracks_from_segments(
            check_frame(segments_frame, "segments", SEGMENT_COLUMNS), ticks
        )
    elif positions_frame is not None and len(positions_frame):
        trips = (
            check_frame(trips_frame, "trips", TRIP_COLUMNS)
            if trips_frame is not None and len(trips_frame)
            else None
        )
        plan.tracks = tracks_from_positions(
            check_frame(positions_frame, "positions", POSITION_COLUMNS),
            ticks,
            trips=trips,
            layout=plan.layout,
        )
    elif trips_frame is not None and len(trips_frame):
        plan.tracks = tracks_from_trips(
            check_frame(trips_frame, "trips", TRIP_COLUMNS), ticks, plan.layout
        )
    elif plan.u_a is not None:
        route_delays = factory.route_delays if delays is None else np.asarray(delays, dtype=float)
        if (
            route_delays.shape != (factory.n_routes,)
            or not np.isfinite(route_delays).all()
            or (route_delays < 0).any()
            or (route_delays != np.round(route_delays)).any()
        ):
            raise RecordingError(
                "record_run",
                "delays",
                np.asarray(route_delays).tolist(),
                f"{factory.n_routes} whole numbers of steps >= 0, one per route",
            )
        plan.transit = transit_points(
            np.nan_to_num(plan.u_a), route_delays, ticks, sps, plan.layout
        )
    plan.events = _events(events_frame, trips_frame, steps)
    try:
        _write(plan, target, name or factory.name)
    except OSError as exc:  # e.g. a full disk, or a directory that became read-only
        raise RecordingError(
            "record_run", "rrd_path", str(target), f"a writable file path ({exc})"
        ) from exc
    if spawn:
        open_viewer(target)
    return target


def open_viewer(rrd_path: Path) -> subprocess.Popen:
    """Open ``rrd_path`` in the rerun viewer, a detached process (needs a display)."""
    return subprocess.Popen([sys.executable, "-m", "rerun", str(rrd_path)], start_new_session=True)


def _events(events_frame: pd.DataFrame | None, trips_frame: pd.DataFrame | None, steps: int):
    frames = []
    if events_frame is not None and len(events_frame):
        frames.append(check_frame(events_frame, "events", EVENT_COLUMNS)[list(EVENT_COLUMNS)])
    has_lost = bool(frames) and (frames[0]["kind"].astype(str) == "lost_dispatch").any()
    if trips_frame is not None and len(trips_frame) and not has_lost:
        frames.append(lost_dispatch_events(check_frame(trips_frame, "trips", TRIP_COLUMNS)))
    frames = [f for f in frames if len(f)]
    if not frames:
        return None
    return event_rows(pd.concat(frames, ignore_index=True), steps)


def _write(plan: Plan, target: Path, name: str) -> None:
    # No wall-clock start time among the properties (the name is sent below) and no
    # wall-clock timeline: the content depends only on the run.
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4(), send_properties=False)
    rec.set_log_time_enabled(False)
    with atomic_path(target, suffix=".part.rrd") as tmp:
        try:
            rec.save(tmp, default_blueprint=default_blueprint(plan.layout))
            rec.send_recording_name(name)
            log_static(rec, plan)
            log_series(rec, plan)
            log_floor(rec, plan)
        finally:
            rec.disconnect()  # flushes and writes the footer
        if tmp.stat().st_size == 0:
            # RERUN=off in the environment makes save() a silent no-op.
            raise RecordingError(
                "rerun", "RERUN", os.environ.get("RERUN"), "unset (recording is disabled)"
            )
