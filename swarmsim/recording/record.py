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
from swarmsim.recording import paths
from swarmsim.recording import series as _series
from swarmsim.recording.blueprint import default_blueprint
from swarmsim.recording.columns import send_scalar_series
from swarmsim.recording.events import event_rows, lost_dispatch_events
from swarmsim.recording.floor import FloorLayout, stock_bars
from swarmsim.recording.inputs import (
    EVENT_COLUMNS,
    POSITION_COLUMNS,
    ROUTE_COLUMNS,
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
    tick_steps,
    tracks_from_positions,
    tracks_from_trips,
    transit_points,
)
from swarmsim.recording.palette import STATE_RGB, STATES, stock_colors
from swarmsim.recording.series import REALIZED_WINDOW, route_arrays, trailing_mean

__all__ = ["APPLICATION_ID", "record_run"]

#: rerun application id of swarmsim recordings.
APPLICATION_ID = "swarmsim"

#: Draw order on the floor: routes under frames under stock bars under moving points.
_ORDER_ROUTES, _ORDER_FRAMES, _ORDER_STOCK, _ORDER_POINTS = 5.0, 10.0, 11.0, 30.0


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
    plan = _Plan(factory, levels, steps, sps, float(step_seconds))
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


class _Plan:
    """Everything a recording holds, as arrays, before anything is written."""

    def __init__(
        self, factory: Factory, levels: np.ndarray, steps: int, sps: int, dt: float
    ) -> None:
        self.factory, self.levels, self.steps, self.sps, self.dt = factory, levels, steps, sps, dt
        self.layout = FloorLayout.from_factory(factory)
        self.stability: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty(0))
        self.u_c: np.ndarray | None = None
        self.u_a: np.ndarray | None = None
        self.tracks = None
        self.transit = None
        self.events: tuple | None = None

    def step_times(self, step: np.ndarray) -> list[rr.TimeColumn]:
        step = np.asarray(step, dtype=np.int64)
        return [
            rr.TimeColumn("step", sequence=step),
            rr.TimeColumn("sim_time", duration=step * self.dt),
        ]

    def tick_times(self) -> list[rr.TimeColumn]:
        ticks = sample_ticks(self.steps, self.sps)
        return [
            rr.TimeColumn("step", sequence=tick_steps(ticks)),
            rr.TimeColumn("sim_time", duration=ticks * self.dt),
        ]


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


def _write(plan: _Plan, target: Path, name: str) -> None:
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    # No wall-clock timeline: the content depends only on the run.
    rec.set_log_time_enabled(False)
    with atomic_path(target, suffix=".part.rrd") as tmp:
        try:
            rec.save(tmp, default_blueprint=default_blueprint(plan.layout))
            rec.send_recording_name(name)
            _log_static(rec, plan)
            _log_series(rec, plan)
            _log_floor(rec, plan)
        finally:
            rec.disconnect()  # flushes and writes the footer
        if tmp.stat().st_size == 0:
            # RERUN=off in the environment makes save() a silent no-op.
            raise RecordingError(
                "rerun", "RERUN", os.environ.get("RERUN"), "unset (recording is disabled)"
            )


def _log_static(rec: rr.RecordingStream, plan: _Plan) -> None:
    f, lay = plan.factory, plan.layout
    ids = [str(p) for p in f.pp_ids]
    rec.log(
        paths.GRAPH,
        rr.GraphNodes(node_ids=ids, positions=lay.graph_xy, labels=[f"PP {p}" for p in ids]),
        rr.GraphEdges(
            edges=[(ids[s], ids[d]) for s, d in f.routes.tolist()], graph_type=rr.GraphType.Directed
        ),
        static=True,
        strict=True,
    )
    rec.log(
        paths.FLOOR,
        rr.AnnotationContext([(k, s, STATE_RGB[s]) for k, s in enumerate(STATES)]),
        static=True,
        strict=True,
    )
    centres, halves = lay.frame_boxes()
    rec.log(
        paths.FRAMES,
        rr.Boxes2D(
            centers=centres,
            half_sizes=halves,
            labels=[f"PP {p}" for p in ids],
            colors=[(90, 90, 90)],
            radii=0.02 * lay.half_side,
            draw_order=_ORDER_FRAMES,
        ),
        static=True,
        strict=True,
    )
    rec.log(
        paths.ROUTES_FLOOR,
        rr.LineStrips2D(
            lay.segments,
            radii=0.04 * lay.half_side,
            colors=[(170, 170, 170)],
            labels=[
                f"route {k + 1}: {ids[s]} -> {ids[d]}" for k, (s, d) in enumerate(f.routes.tolist())
            ],
            show_labels=False,
            draw_order=_ORDER_ROUTES,
        ),
        static=True,
        strict=True,
    )


def _log_series(rec: rr.RecordingStream, plan: _Plan) -> None:
    f, steps = plan.factory, plan.steps
    # The 2N buffers and the two stability measures share the steps 0..T: one batch for all.
    entities = [paths.buffer_path(i + 1, b) for i in range(f.n_pp) for b in ("input", "output")]
    names = [f"PP {pp} {b}" for pp in f.pp_ids for b in ("input", "output")]
    entities += [paths.STABILITY_SPREAD, paths.STABILITY_V]
    names += ["spread (std of the 2N levels)", "storage function V"]
    send_scalar_series(
        rec,
        entities,
        names,
        np.column_stack([plan.levels, *plan.stability]),
        np.arange(steps + 1),
        plan.dt,
    )
    if plan.u_c is not None:
        route_times = plan.step_times(np.arange(steps))
        realized = trailing_mean(np.nan_to_num(plan.u_a), REALIZED_WINDOW)
        m = f.n_routes
        signals = {
            "u_c": (plan.u_c, "u_c", True),
            "realized": (realized, f"realized ({REALIZED_WINDOW}-step mean u_a)", True),
            "u_a": (np.nan_to_num(plan.u_a), "u_a", False),
        }
        for signal, (vals, label, visible) in signals.items():
            path = paths.route_path(signal)
            rec.log(
                path,
                rr.SeriesLines(
                    names=[f"r{k + 1} {label}" for k in range(m)], visible_series=[visible] * m
                ),
                static=True,
                strict=True,
            )
            rec.send_columns(
                path,
                indexes=route_times,
                columns=rr.Scalars.columns(scalars=np.ascontiguousarray(vals).ravel()).partition(
                    [m] * steps
                ),
                strict=True,
            )
    if plan.events is not None:
        time, step, text, level = plan.events
        rec.send_columns(
            paths.EVENTS,
            indexes=[
                rr.TimeColumn("step", sequence=step),
                rr.TimeColumn("sim_time", duration=time * plan.dt),
            ],
            columns=rr.TextLog.columns(text=text, level=level),
            strict=True,
        )


def _log_floor(rec: rr.RecordingStream, plan: _Plan) -> None:
    lay, steps, nb = plan.layout, plan.steps, plan.factory.n_buffers
    # A bar is full at the run's largest stock, so the whole run shares one scale.
    scale = float(np.abs(plan.levels).max()) or 1.0
    centres, halves = stock_bars(lay, plan.levels, scale)
    rec.log(
        paths.STOCK,
        rr.Boxes2D.from_fields(radii=0.02 * lay.half_side, draw_order=_ORDER_STOCK),
        static=True,
        strict=True,
    )
    rec.send_columns(
        paths.STOCK,
        indexes=plan.step_times(np.arange(steps + 1)),
        columns=rr.Boxes2D.columns(
            centers=centres.reshape(-1, 2),
            half_sizes=halves.reshape(-1, 2),
            colors=stock_colors(plan.levels, scale).ravel(),
        ).partition([nb] * (steps + 1)),
        strict=True,
    )
    radius = lay.vehicle_radius
    if plan.tracks is not None:
        tr = plan.tracks
        n_ticks, n_veh = tr.state.shape
        rec.log(
            paths.VEHICLES,
            rr.Points2D.from_fields(
                labels=[str(v) for v in tr.ids], radii=radius, draw_order=_ORDER_POINTS
            ),
            static=True,
            strict=True,
        )
        rec.send_columns(
            paths.VEHICLES,
            indexes=plan.tick_times(),
            columns=rr.Points2D.columns(
                positions=tr.xy.reshape(-1, 2), class_ids=tr.state.ravel()
            ).partition([n_veh] * n_ticks),
            strict=True,
        )
    elif plan.transit is not None:
        tp = plan.transit
        rec.log(
            paths.TRANSIT,
            rr.Points2D.from_fields(radii=radius, draw_order=_ORDER_POINTS),
            static=True,
            strict=True,
        )
        rec.send_columns(
            paths.TRANSIT,
            indexes=plan.tick_times(),
            columns=rr.Points2D.columns(positions=tp.xy, class_ids=tp.state).partition(tp.lengths),
            strict=True,
        )
