"""``record_run``: one replicate of a run as a rerun recording (.rrd), columnar.

Everything is checked and prepared as numpy arrays first (a :class:`Plan`, so bad input
fails before a file is opened), then sent with a handful of calls, one per entity for the
whole run: the static factory and floor, the time series, and the moving points. The file
is written to a temporary name beside the target and renamed over it once the stream is
closed, so a failed recording leaves no half-written .rrd. No viewer is started and no port
is opened unless ``spawn=True``.

Entity paths (the layout users and tests rely on; docs/rerun.md):

* ``/factory/graph``: the factory graph (GraphNodes, GraphEdges), static.
* ``/factory/floor``: the floor in metres; under it ``pps`` (frames, static), ``routes``
  (static), ``stock`` (two bars per PP, one row per step), ``vehicles`` (vehicle level,
  class ids = states, labels = vehicle ids) or ``transit`` (aggregate model).
* ``/buffers/pp{i}/input``, ``/buffers/pp{i}/output`` (``i`` 1-based), ``/stability/spread``,
  ``/stability/V``: Scalars, one row per step 0..T.
* ``/routes/u_c``, ``/routes/realized``, ``/routes/u_a``: one series per route, steps 0..T-1.
* ``/events``: TextLog.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from swarmsim.factory.factory import Factory
from swarmsim.io import atomic_path
from swarmsim.recording.floor import STATE_RGB, STATES, FloorLayout, stock_bars, stock_colors
from swarmsim.recording.inputs import (
    ROUTE_COLUMNS,
    SEGMENT_COLUMNS,
    RecordingError,
    check_frame,
    check_levels,
    check_rrd_target,
    event_rows,
    route_arrays,
)
from swarmsim.recording.motion import (
    VehicleTracks,
    check_tracks,
    sample_ticks,
    tick_steps,
    tracks_from_segments,
    transit_points,
)

__all__ = ["APPLICATION_ID", "record_run", "send_scalar_series", "storage", "trailing_mean"]

#: rerun application id of swarmsim recordings.
APPLICATION_ID = "swarmsim"

GRAPH, FLOOR, EVENTS = "/factory/graph", "/factory/floor", "/events"
FRAMES, STOCK, ROUTES_FLOOR = f"{FLOOR}/pps", f"{FLOOR}/stock", f"{FLOOR}/routes"
VEHICLES, TRANSIT = f"{FLOOR}/vehicles", f"{FLOOR}/transit"

#: Draw order on the floor: routes under frames under stock bars under moving points.
_ORDER_ROUTES, _ORDER_FRAMES, _ORDER_STOCK, _ORDER_POINTS = 5.0, 10.0, 11.0, 30.0

#: Window (steps) of the trailing mean of ``u_a`` plotted as a route's realized transport:
#: ``E[u_a] = u_c``, so over a window the mean of ``u_a`` tracks the guidance ``u_c`` unless
#: the floor (a small fleet, empty buffers) fails to deliver it.
REALIZED_WINDOW = 10


def storage(levels: np.ndarray) -> np.ndarray:
    """Storage function ``V = 0.5 * sum_j (x_j - mean(x))^2`` at each step (units squared)."""
    x = np.asarray(levels, dtype=float)
    dev = x - x.mean(axis=1, keepdims=True)
    return 0.5 * np.einsum("ij,ij->i", dev, dev)


def trailing_mean(values: np.ndarray, window: int = REALIZED_WINDOW) -> np.ndarray:
    """Mean of the last ``min(window, t+1)`` rows at each row ``t`` (axis 0)."""
    v = np.asarray(values, dtype=float)
    csum = np.cumsum(np.concatenate([np.zeros((1, *v.shape[1:])), v]), axis=0)
    t = np.arange(1, v.shape[0] + 1)
    lo = np.maximum(t - window, 0)
    n = (t - lo).reshape(-1, *([1] * (v.ndim - 1)))
    return (csum[t] - csum[lo]) / n


def record_run(
    rrd_path: str | os.PathLike,
    *,
    factory: Factory,
    levels: np.ndarray,
    steps: int,
    routes_frame: pd.DataFrame | None = None,
    segments_frame: pd.DataFrame | None = None,
    vehicle_tracks: VehicleTracks | None = None,
    trips_frame: pd.DataFrame | None = None,
    events_frame: pd.DataFrame | None = None,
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
    segments_frame:
        Vehicle level: ``segments.parquet`` rows of this replicate, every vehicle's state
        segments, sampled exactly at the ticks.
    vehicle_tracks:
        Vehicle level: positions already sampled at the recording's ``T * samples_per_step
        + 1`` ticks (:func:`~swarmsim.recording.motion.tracks_from_samples`); drawn instead
        of ``segments_frame``.
    trips_frame, events_frame:
        ``trips.parquet`` and ``events.parquet`` rows (``time`` in steps, ``kind``,
        ``text``): the event log; the trips' lost dispatches are added to it unless the
        events list them already.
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
    sps = samples_per_step
    if isinstance(sps, bool) or not isinstance(sps, int | np.integer) or sps < 1:
        raise RecordingError("record_run", "samples_per_step", sps, "an integer >= 1")
    if not (np.isfinite(step_seconds) and step_seconds > 0):
        raise RecordingError(
            "record_run", "step_seconds", step_seconds, "a positive number of seconds"
        )
    plan = Plan(factory, levels, steps, int(sps), float(step_seconds))
    plan.stability = (levels.std(axis=1), storage(levels))  # spread: population std
    if routes_frame is not None:
        frame = check_frame(routes_frame, "routes", ROUTE_COLUMNS)
        plan.u_c, plan.u_a = route_arrays(frame, steps, factory.n_routes)
    ticks = sample_ticks(steps, plan.sps)
    if vehicle_tracks is not None:
        plan.tracks = check_tracks(vehicle_tracks, ticks)
    elif segments_frame is not None and len(segments_frame):
        frame = check_frame(segments_frame, "segments", SEGMENT_COLUMNS)
        plan.tracks = tracks_from_segments(frame, ticks)
    elif plan.u_a is not None:
        d = factory.route_delays if delays is None else np.asarray(delays, dtype=float)
        if (
            d.shape != (factory.n_routes,)
            or not np.isfinite(d).all()
            or (d < 0).any()
            or (d != np.round(d)).any()
        ):
            raise RecordingError(
                "record_run",
                "delays",
                np.asarray(d).tolist(),
                f"{factory.n_routes} whole numbers of steps >= 0, one per route",
            )
        plan.transit = transit_points(np.nan_to_num(plan.u_a), d, ticks, plan.sps, plan.layout)
    plan.events = event_rows(events_frame, trips_frame, steps)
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


class Plan:
    """Everything a recording holds, as arrays, before anything is written."""

    def __init__(
        self, factory: Factory, levels: np.ndarray, steps: int, sps: int, dt: float
    ) -> None:
        self.factory, self.levels, self.steps, self.sps, self.dt = factory, levels, steps, sps, dt
        self.layout = FloorLayout.from_factory(factory)
        self.stability: tuple[np.ndarray, np.ndarray] = (np.empty(0), np.empty(0))
        self.u_c: np.ndarray | None = None
        self.u_a: np.ndarray | None = None
        self.tracks: VehicleTracks | None = None
        self.transit = None
        self.events: tuple | None = None

    def times(self, step: np.ndarray, tau: np.ndarray | None = None) -> list[rr.TimeColumn]:
        """Time columns of rows at ``step`` (and ``tau`` steps of sim time, default ``step``)."""
        step = np.asarray(step, dtype=np.int64)
        tau = step if tau is None else tau
        return [
            rr.TimeColumn("step", sequence=step),
            rr.TimeColumn("sim_time", duration=np.asarray(tau) * self.dt),
        ]

    def tick_times(self) -> list[rr.TimeColumn]:
        ticks = sample_ticks(self.steps, self.sps)
        return self.times(tick_steps(ticks), ticks)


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


def default_blueprint(layout: FloorLayout | None = None) -> rrb.Blueprint:
    """Floor and graph on the left; buffers / routes / stability plots and the event log on
    the right; the time panel on ``sim_time``. With ``layout`` the floor view opens on the
    whole floor, with room for the PP frames and their labels."""
    bounds = None
    if layout is not None:
        margin = 2.0 * layout.half_side
        lo, hi = layout.pp_xy.min(axis=0) - margin, layout.pp_xy.max(axis=0) + margin
        bounds = rrb.VisualBounds2D(
            x_range=[float(lo[0]), float(hi[0])], y_range=[float(lo[1]), float(hi[1])]
        )
    floor = rrb.Spatial2DView(
        name="Floor", origin="/factory", contents=[f"{FLOOR}/**"], visual_bounds=bounds
    )
    plots = rrb.Tabs(
        rrb.TimeSeriesView(name="Buffers", origin="/buffers"),
        rrb.TimeSeriesView(name="Routes", origin="/routes"),
        rrb.TimeSeriesView(name="Stability", origin="/stability"),
        active_tab=0,
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(floor, rrb.GraphView(name="Topology", origin=GRAPH), row_shares=[3, 2]),
            rrb.Vertical(plots, rrb.TextLogView(name="Events", origin=EVENTS), row_shares=[3, 1]),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=True,
    )


def log_static(rec: rr.RecordingStream, plan: Plan) -> None:
    f, lay = plan.factory, plan.layout
    ids = [str(p) for p in f.pp_ids]
    edges = [(ids[s], ids[d]) for s, d in f.routes.tolist()]
    static = {"static": True, "strict": True}
    rec.log(
        GRAPH,
        rr.GraphNodes(node_ids=ids, positions=lay.graph_xy, labels=[f"PP {p}" for p in ids]),
        rr.GraphEdges(edges=edges, graph_type=rr.GraphType.Directed),
        **static,
    )
    legend = [(k, s, STATE_RGB[s]) for k, s in enumerate(STATES)]
    rec.log(FLOOR, rr.AnnotationContext(legend), **static)
    centres, halves = lay.frame_boxes()
    frames = rr.Boxes2D(
        centers=centres,
        half_sizes=halves,
        labels=[f"PP {p}" for p in ids],
        colors=[(90, 90, 90)],
        radii=0.02 * lay.half_side,
        draw_order=_ORDER_FRAMES,
    )
    rec.log(FRAMES, frames, **static)
    routes = rr.LineStrips2D(
        lay.segments,
        radii=0.04 * lay.half_side,
        colors=[(170, 170, 170)],
        labels=[f"route {k + 1}: {s} -> {d}" for k, (s, d) in enumerate(edges)],
        show_labels=False,
        draw_order=_ORDER_ROUTES,
    )
    rec.log(ROUTES_FLOOR, routes, **static)


def log_series(rec: rr.RecordingStream, plan: Plan) -> None:
    f, steps = plan.factory, plan.steps
    # The 2N buffers and the two stability measures share the steps 0..T: one batch for all.
    entities = [f"/buffers/pp{i + 1}/{b}" for i in range(f.n_pp) for b in ("input", "output")]
    names = [f"PP {pp} {b}" for pp in f.pp_ids for b in ("input", "output")]
    entities += ["/stability/spread", "/stability/V"]
    names += ["spread (std of the 2N levels)", "storage function V"]
    values = np.column_stack([plan.levels, *plan.stability])
    send_scalar_series(rec, entities, names, values, np.arange(steps + 1), plan.dt)
    if plan.u_c is not None:
        m, u_a = f.n_routes, np.nan_to_num(plan.u_a)
        signals = {  # one entity per signal, one series per route: 3 entities, not 3M
            "u_c": (plan.u_c, "u_c", True),
            "realized": (trailing_mean(u_a), f"realized ({REALIZED_WINDOW}-step mean u_a)", True),
            "u_a": (u_a, "u_a", False),
        }
        for signal, (vals, label, visible) in signals.items():
            lines = rr.SeriesLines(
                names=[f"r{k + 1} {label}" for k in range(m)], visible_series=[visible] * m
            )
            rec.log(f"/routes/{signal}", lines, static=True, strict=True)
            scalars = rr.Scalars.columns(scalars=np.ascontiguousarray(vals).ravel())
            rec.send_columns(
                f"/routes/{signal}",
                indexes=plan.times(np.arange(steps)),
                columns=scalars.partition([m] * steps),
                strict=True,
            )
    if plan.events is not None:
        time, step, text, level = plan.events
        rec.send_columns(
            EVENTS,
            indexes=plan.times(step, time),
            columns=rr.TextLog.columns(text=text, level=level),
            strict=True,
        )


def log_floor(rec: rr.RecordingStream, plan: Plan) -> None:
    lay, steps, nb = plan.layout, plan.steps, plan.factory.n_buffers
    # A bar is full at the run's largest stock, so the whole run shares one scale.
    scale = float(np.abs(plan.levels).max()) or 1.0
    centres, halves = stock_bars(lay, plan.levels, scale)
    bars = rr.Boxes2D.from_fields(radii=0.02 * lay.half_side, draw_order=_ORDER_STOCK)
    rec.log(STOCK, bars, static=True, strict=True)
    rec.send_columns(
        STOCK,
        indexes=plan.times(np.arange(steps + 1)),
        columns=rr.Boxes2D.columns(
            centers=centres.reshape(-1, 2),
            half_sizes=halves.reshape(-1, 2),
            colors=stock_colors(plan.levels, scale).ravel(),
        ).partition([nb] * (steps + 1)),
        strict=True,
    )
    style = {"radii": lay.vehicle_radius, "draw_order": _ORDER_POINTS}
    if plan.tracks is not None:
        tr = plan.tracks
        n_ticks, n_veh = tr.state.shape
        labels = [str(v) for v in tr.ids]
        rec.log(VEHICLES, rr.Points2D.from_fields(labels=labels, **style), static=True, strict=True)
        points = rr.Points2D.columns(positions=tr.xy.reshape(-1, 2), class_ids=tr.state.ravel())
        rec.send_columns(
            VEHICLES,
            indexes=plan.tick_times(),
            columns=points.partition([n_veh] * n_ticks),
            strict=True,
        )
    elif plan.transit is not None:
        tp = plan.transit
        rec.log(TRANSIT, rr.Points2D.from_fields(**style), static=True, strict=True)
        points = rr.Points2D.columns(positions=tp.xy, class_ids=tp.state)
        rec.send_columns(
            TRANSIT, indexes=plan.tick_times(), columns=points.partition(tp.lengths), strict=True
        )


def send_scalar_series(
    rec: rr.RecordingStream,
    entities: Sequence[str],
    names: Sequence[str],
    values: np.ndarray,
    step: np.ndarray,
    step_seconds: float,
) -> None:
    """Log ``values[:, k]`` as the Scalars series of ``entities[k]``, named ``names[k]``.

    ``values`` is ``(S, K)``; row ``s`` is at ``step[s]`` on the ``step`` timeline and at
    ``step[s] * step_seconds`` seconds on ``sim_time``. The names are logged static
    (``SeriesLines``), as ``rec.log(entity, rr.SeriesLines(names=...), static=True)`` would.

    One call for all: a ``send_columns`` per entity costs about half a millisecond of
    Python, which on a 200-PP floor dominated the recording. rerun's ``send_record_batch``
    takes one Arrow batch whose columns carry their entity path in the field metadata and
    splits it into one chunk per entity natively (the file holds the same entities,
    components and rows as with ``send_columns``).
    """
    values = np.asarray(values, dtype=np.float64)
    step = np.asarray(step, dtype=np.int64)
    n_rows, n_series = values.shape
    if len(entities) != n_series or len(names) != n_series or step.shape != (n_rows,):
        raise ValueError(
            f"send_scalar_series: {len(entities)} entities, {len(names)} names, "
            f"values {values.shape}, step {step.shape}: need K entities and names for (S, K) "
            "values and S steps"
        )
    offsets = pa.array(np.arange(n_rows + 1, dtype=np.int32))  # one value per row
    sim_ns = np.rint(step * (step_seconds * 1e9)).astype(np.int64)
    fields = [pa.field("step", pa.int64()), pa.field("sim_time", pa.duration("ns"))]
    fields += _fields(entities, rr.Scalars.descriptor_scalars(), pa.float64())
    arrays = [pa.array(step), pa.array(sim_ns, type=pa.duration("ns"))]
    arrays += [
        pa.ListArray.from_arrays(offsets, pa.array(c)) for c in np.ascontiguousarray(values.T)
    ]
    rec.send_record_batch(
        pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields)), index=["step", "sim_time"]
    )
    rec.send_record_batch(
        pa.RecordBatch.from_arrays(
            [pa.array([[str(n)]], type=pa.list_(pa.string())) for n in names],
            schema=pa.schema(_fields(entities, rr.SeriesLines.descriptor_names(), pa.string())),
        ),
        index=None,
    )


def _fields(
    entities: Sequence[str], descriptor: rr.ComponentDescriptor, value_type: pa.DataType
) -> list[pa.Field]:
    """A component column per entity, described as rerun itself describes the component."""
    common = {
        b"rerun:kind": b"data",
        b"rerun:archetype": str(descriptor.archetype).encode(),
        b"rerun:component": str(descriptor.component).encode(),
        b"rerun:component_type": str(descriptor.component_type).encode(),
    }
    kind = pa.list_(value_type)
    return [
        pa.field(
            f"{e}:{descriptor.component}",
            kind,
            metadata={**common, b"rerun:entity_path": e.encode()},
        )
        for e in entities
    ]
