"""What a recording sends: the plan of one recording as arrays, and the calls that log it.

:func:`~swarmsim.recording.record.record_run` validates its input into a :class:`Plan`
(everything as numpy arrays, so bad input fails before a file is opened); the ``log_*``
functions then send it with a handful of ``send_columns`` calls, one per entity for the
whole run: the static factory and floor, the time series, and the moving points.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from swarmsim.factory.factory import Factory
from swarmsim.recording import paths
from swarmsim.recording.columns import send_scalar_series
from swarmsim.recording.floor import FloorLayout, stock_bars
from swarmsim.recording.motion import sample_ticks, tick_steps
from swarmsim.recording.palette import STATE_RGB, STATES, stock_colors
from swarmsim.recording.series import REALIZED_WINDOW, trailing_mean

__all__ = ["Plan", "log_floor", "log_series", "log_static"]

#: Draw order on the floor: routes under frames under stock bars under moving points.
_ORDER_ROUTES, _ORDER_FRAMES, _ORDER_STOCK, _ORDER_POINTS = 5.0, 10.0, 11.0, 30.0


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


def log_static(rec: rr.RecordingStream, plan: Plan) -> None:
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


def log_series(rec: rr.RecordingStream, plan: Plan) -> None:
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


def log_floor(rec: rr.RecordingStream, plan: Plan) -> None:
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
