"""Recordings read back with rerun's RrdReader: entities, steps, values, positions, events."""

from __future__ import annotations

import math
import uuid

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from swarmsim.factory import Factory, cycle
from swarmsim.recording import RecordingError, record_run

#: Largest distance (metres) of a recorded vehicle from its route segment or PP; float32
#: storage of coordinates ~10 m costs about 1e-6 m.
ON_ROUTE_TOL_M = 1e-4

T = 20  # control steps of the synthetic runs
SPS = 4  # samples per step


pytestmark = pytest.mark.usefixtures("strict_rerun")


@pytest.fixture
def cyc4() -> Factory:
    """Cycle of 4 PPs (routes 1->2, 2->3, 3->4, 4->1), route delays 2 steps."""
    g = cycle(4)
    for e in g.edges:
        g.edges[e]["delay"] = 2
    return Factory.from_graph(g, h=0.1, input_levels=[5, 6, 7, 8], output_levels=[1, 2, 3, 4])


def synthetic_levels(steps: int, n_buffers: int) -> np.ndarray:
    """Distinct, hand-checkable levels: buffer j at step t is 100 j + t + 0.25 (some < 0)."""
    t = np.arange(steps + 1)[:, None]
    j = np.arange(n_buffers)[None, :]
    return 100.0 * j + t + 0.25 - 10.0 * (j == 0)


@pytest.fixture
def trips() -> pd.DataFrame:
    """Vehicle 7: loaded 1->2 over [2, 4], idle at 2, virtual 2->1 over [6, 10].
    Vehicle 3: loaded 3->4 over [1, 5], loaded 4->1 over [5, 9], empty 1->3 over [11, 13]
    (no route), and one lost dispatch on route 2 at 12."""
    rows = [
        (7, 1, 1, 2, 1, "loaded", 2.0, 4.0),
        (7, 1, 2, 1, -1, "virtual", 6.0, 10.0),
        (3, 3, 3, 4, 1, "loaded", 1.0, 5.0),
        (3, 4, 4, 1, 1, "loaded", 5.0, 9.0),
        (3, 0, 1, 3, 1, "empty", 11.0, 13.0),
        (3, 2, 2, 3, 1, "lost", 12.0, math.nan),
    ]
    cols = ["vehicle", "route", "origin", "destination", "direction", "kind", "depart", "arrive"]
    return pd.DataFrame(rows, columns=cols).assign(replicate=0)


@pytest.fixture
def routes_frame() -> pd.DataFrame:
    """u_c = 0.1 * route everywhere; u_a = +1 on route 1 at step 3, -1 on route 2 at step 5."""
    step = np.repeat(np.arange(T), 4)
    route = np.tile(np.arange(1, 5), T)
    u_a = np.zeros(4 * T)
    u_a[(step == 3) & (route == 1)] = 1.0
    u_a[(step == 5) & (route == 2)] = -1.0
    return pd.DataFrame(
        {"replicate": 0, "step": step, "route": route, "u_c": 0.1 * route, "u_a": u_a}
    )


EVENTS = pd.DataFrame(
    {
        "replicate": 0,
        "time": [15.0, 7.5],
        "kind": ["disturbance", "breakdown"],
        "text": ["-15 at PP 4 output", "v 3"],
    }
)


# ---------------------------------------------------------------------- reading helpers
def rows(path, entity: str, component: str) -> pa.Table:
    """All temporal rows of ``component`` on ``entity``, sorted by sim_time then step."""
    chunks = (
        RrdReader(path)
        .stream()
        .filter(content=entity, is_static=False, components=component)
        .to_chunks()
    )
    tables = [
        pa.Table.from_batches([c.to_record_batch()]).select(["step", "sim_time", component])
        for c in chunks
    ]
    return pa.concat_tables(tables).sort_by([("sim_time", "ascending"), ("step", "ascending")])


def sim_seconds(table: pa.Table) -> np.ndarray:
    return table.column("sim_time").cast(pa.int64()).to_numpy() / 1e9  # duration[ns]


def entity_paths(path) -> set[str]:
    return set(RrdReader(path).store().schema().entity_paths())


def seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` (K, 2) to the segment a-b."""
    ab = b - a
    denom = float(ab @ ab)
    s = np.clip(((p - a) @ ab) / denom, 0.0, 1.0) if denom > 0 else np.zeros(len(p))
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


def off_route(points: np.ndarray, factory: Factory, extra_segments=()) -> np.ndarray:
    """Distance of each point to the nearest route segment, extra segment, or PP."""
    xy = factory.positions
    segs = [(xy[s], xy[d]) for s, d in factory.routes] + [(xy[a], xy[b]) for a, b in extra_segments]
    d = np.min([seg_distance(points, a, b) for a, b in segs], axis=0)
    d_pp = np.min(np.linalg.norm(points[:, None, :] - xy[None], axis=2), axis=1)
    return np.minimum(d, d_pp)


# ---------------------------------------------------------------------- vehicle level
def trip_segments(trips: pd.DataFrame, factory: Factory, steps: int) -> pd.DataFrame:
    """``segments.parquet`` rows of the vehicles of ``trips``: each trip that arrives is a
    segment at constant speed from its origin PP to its destination PP; before its first
    trip a vehicle waits, idle, at that trip's origin, and between and after its trips at
    the PP where the last one ended (until ``steps``)."""
    xy, rows = factory.positions, []
    ran = trips[(trips["kind"] != "lost") & trips["arrive"].notna()]
    for v, f in ran.sort_values("depart").groupby("vehicle"):
        t, here = 0.0, int(f["origin"].iloc[0]) - 1
        for trip in f.itertuples():
            o, d = int(trip.origin) - 1, int(trip.destination) - 1
            rows.append((v, t, trip.depart, "idle", 0, *xy[here], *xy[o]))
            rows.append((v, trip.depart, trip.arrive, trip.kind, trip.route, *xy[o], *xy[d]))
            t, here = trip.arrive, d
        rows.append((v, t, float(steps), "idle", 0, *xy[here], *xy[here]))
    return pd.DataFrame(
        rows, columns=["vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by"]
    )


@pytest.fixture
def vehicle_rrd(tmp_path, cyc4, trips, routes_frame):
    path = tmp_path / "veh.rrd"
    record_run(
        path,
        factory=cyc4,
        levels=synthetic_levels(T, 8),
        steps=T,
        routes_frame=routes_frame,
        segments_frame=trip_segments(trips, cyc4, T),
        trips_frame=trips,
        events_frame=EVENTS,
        samples_per_step=SPS,
    )
    return path


def test_entity_paths(vehicle_rrd):
    paths = entity_paths(vehicle_rrd)
    want = {f"/buffers/pp{i}/{b}" for i in range(1, 5) for b in ("input", "output")}
    want |= {"/routes/u_c", "/routes/realized", "/routes/u_a"}
    want |= {
        "/factory/graph",
        "/factory/floor/pps",
        "/factory/floor/routes",
        "/factory/floor/stock",
    }
    want |= {"/factory/floor/vehicles", "/stability/spread", "/stability/V", "/events"}
    assert want <= paths
    assert "/factory/floor/transit" not in paths  # vehicles, not aggregate transit points


def test_buffer_values_equal_levels_at_chosen_steps(vehicle_rrd):
    levels = synthetic_levels(T, 8)
    for pp, buffer, col in ((1, "input", 0), (2, "output", 3), (4, "output", 7)):
        t = rows(vehicle_rrd, f"/buffers/pp{pp}/{buffer}", "Scalars:scalars")
        assert t.num_rows == T + 1
        steps = t.column("step").to_pylist()
        assert steps == list(range(T + 1))
        vals = t.column("Scalars:scalars").to_pylist()
        for s in (0, 7, 20):
            assert vals[s] == [levels[s, col]]
    # by hand: PP 1 input at step 7 is 7 + 0.25 - 10, PP 2 output at 20 is 300 + 20.25
    assert rows(vehicle_rrd, "/buffers/pp1/input", "Scalars:scalars").column("Scalars:scalars")[
        7
    ].as_py() == [-2.75]
    assert rows(vehicle_rrd, "/buffers/pp2/output", "Scalars:scalars").column("Scalars:scalars")[
        20
    ].as_py() == [320.25]


def test_sim_time_is_one_second_per_step(vehicle_rrd):
    t = rows(vehicle_rrd, "/buffers/pp1/input", "Scalars:scalars")
    np.testing.assert_allclose(sim_seconds(t), np.arange(T + 1))


def test_stability_series_computed_from_levels(vehicle_rrd):
    x = synthetic_levels(T, 8)
    dev = x - x.mean(axis=1, keepdims=True)
    v = rows(vehicle_rrd, "/stability/V", "Scalars:scalars").column("Scalars:scalars").to_pylist()
    sd = (
        rows(vehicle_rrd, "/stability/spread", "Scalars:scalars")
        .column("Scalars:scalars")
        .to_pylist()
    )
    np.testing.assert_allclose(np.ravel(v), 0.5 * (dev**2).sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(np.ravel(sd), np.sqrt((dev**2).mean(axis=1)), rtol=1e-12)


def test_route_series(vehicle_rrd):
    def route1(signal):
        t = rows(vehicle_rrd, f"/routes/{signal}", "Scalars:scalars")
        assert t.num_rows == T  # steps 0..T-1
        cells = np.array(t.column("Scalars:scalars").to_pylist())
        assert cells.shape == (T, 4)  # one series per route, in route order
        return cells[:, 0]

    vals = np.column_stack([route1("u_c"), route1("realized"), route1("u_a")])
    np.testing.assert_allclose(vals[:, 0], 0.1)
    assert vals[3, 2] == 1.0 and vals[:, 2].sum() == 1.0
    # realized = mean of u_a over the last 10 steps: 1/10 from step 3 to 12, 0 before and after
    np.testing.assert_allclose(
        vals[:, 1], [0.0] * 3 + [1 / 4, 1 / 5, 1 / 6, 1 / 7, 1 / 8, 1 / 9] + [0.1] * 4 + [0] * 7
    )


def vehicle_positions(path):
    """(ticks, V, 2) positions, (ticks, V) class ids and the tick times (steps)."""
    pos = rows(path, "/factory/floor/vehicles", "Points2D:positions")
    cls = rows(path, "/factory/floor/vehicles", "Points2D:class_ids")
    xy = np.array(pos.column("Points2D:positions").to_pylist(), dtype=float)
    return (
        xy,
        np.array(cls.column("Points2D:class_ids").to_pylist()),
        sim_seconds(pos),
        pos.column("step").to_numpy(),
    )


def test_vehicle_rows_and_step_timeline(vehicle_rrd):
    xy, _, tau, step = vehicle_positions(vehicle_rrd)
    assert xy.shape == (T * SPS + 1, 2, 2)  # ticks, vehicles (ids 3 and 7), xy
    np.testing.assert_allclose(tau, np.arange(T * SPS + 1) / SPS)
    # a sample inside step s's motion (s-1 < tau <= s) is on step s
    np.testing.assert_array_equal(step, np.ceil(np.arange(T * SPS + 1) / SPS).astype(int))


def test_vehicle_positions_by_hand(vehicle_rrd, cyc4):
    xy, cls, tau, _ = vehicle_positions(vehicle_rrd)
    p = cyc4.positions
    v3, v7 = 0, 1  # ids sorted: 3, 7
    at = {round(t * SPS): i for i, t in enumerate(tau)}
    idle, loaded, virtual, empty = 0, 1, 2, 3
    # vehicle 7 waits at PP 1 before its first trip, is half-way 1->2 at 3, idle at PP 2 at 5,
    # half-way back (virtual) at 8
    np.testing.assert_allclose(xy[at[0], v7], p[0], atol=1e-6)
    assert cls[at[0], v7] == idle
    np.testing.assert_allclose(xy[at[3 * SPS], v7], (p[0] + p[1]) / 2, atol=1e-6)
    assert cls[at[3 * SPS], v7] == loaded
    np.testing.assert_allclose(xy[at[5 * SPS], v7], p[1], atol=1e-6)
    assert cls[at[5 * SPS], v7] == idle
    np.testing.assert_allclose(xy[at[8 * SPS], v7], (p[1] + p[0]) / 2, atol=1e-6)
    assert cls[at[8 * SPS], v7] == virtual
    # vehicle 3: a quarter of 3->4 at tau = 2, three quarters of 4->1 at 8, empty 1->3 at 12
    np.testing.assert_allclose(xy[at[2 * SPS], v3], p[2] + 0.25 * (p[3] - p[2]), atol=1e-6)
    np.testing.assert_allclose(xy[at[8 * SPS], v3], p[3] + 0.75 * (p[0] - p[3]), atol=1e-6)
    np.testing.assert_allclose(xy[at[12 * SPS], v3], (p[0] + p[2]) / 2, atol=1e-6)
    assert cls[at[12 * SPS], v3] == empty
    np.testing.assert_allclose(xy[at[20 * SPS], v3], p[2], atol=1e-6)


def test_every_vehicle_position_on_its_route_or_at_a_pp(vehicle_rrd, cyc4):
    xy, *_ = vehicle_positions(vehicle_rrd)
    # the empty trip 1 -> 3 uses no route: its straight segment is allowed too
    d = off_route(xy.reshape(-1, 2), cyc4, extra_segments=[(0, 2)])
    assert d.max() <= ON_ROUTE_TOL_M


def test_on_route_check_fails_for_a_point_off_the_route(tmp_path, cyc4):
    """The check above can fail: a vehicle whose segments pass 1 cm off its route."""
    p = cyc4.positions
    mid = (p[0] + p[1]) / 2
    normal = np.array([-(p[1] - p[0])[1], (p[1] - p[0])[0]]) / np.linalg.norm(p[1] - p[0])
    off = mid + 0.01 * normal
    frame = pd.DataFrame(
        [(1, 0.0, 1.0, "loaded", 1, *p[0], *off), (1, 1.0, 2.0, "loaded", 1, *off, *p[1])],
        columns=["vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by"],
    )
    path = tmp_path / "off.rrd"
    record_run(path, factory=cyc4, levels=synthetic_levels(2, 8), steps=2, segments_frame=frame)
    xy, *_ = vehicle_positions(path)
    d = off_route(xy.reshape(-1, 2), cyc4)
    assert d.max() > ON_ROUTE_TOL_M
    assert d.max() == pytest.approx(0.01, rel=1e-3)


def test_events_present(vehicle_rrd):
    t = rows(vehicle_rrd, "/events", "TextLog:text")
    texts = [v[0] for v in t.column("TextLog:text").to_pylist()]
    assert t.column("step").to_pylist() == [8, 12, 15]  # breakdown at 7.5 is on step 8
    assert "breakdown" in texts[0] and "lost dispatch" in texts[1] and "disturbance" in texts[2]
    assert "route 2" in texts[1]
    lv = rows(vehicle_rrd, "/events", "TextLog:level").column("TextLog:level").to_pylist()
    assert [v[0] for v in lv] == ["ERROR", "WARN", "WARN"]


def test_stock_bars_follow_levels(vehicle_rrd):
    t = rows(vehicle_rrd, "/factory/floor/stock", "Boxes2D:half_sizes")
    assert t.num_rows == T + 1
    half = np.array(t.column("Boxes2D:half_sizes").to_pylist())  # (T+1, 8, 2)
    levels = synthetic_levels(T, 8)
    # bar height is proportional to |level| (full at the run's largest level)
    ratio = half[:, :, 1] / (np.abs(levels) / np.abs(levels).max())
    np.testing.assert_allclose(ratio, ratio[0, 1], rtol=1e-5)


# ---------------------------------------------------------------------- aggregate model
def test_aggregate_units_in_transit(tmp_path, cyc4, routes_frame):
    """+1 on route 1 at step 3 and -1 on route 2 at step 5, delay 2: each unit is visible
    strictly between its dispatch at t and its arrival at t + d + 1."""
    path = tmp_path / "agg.rrd"
    record_run(
        path, factory=cyc4, levels=synthetic_levels(T, 8), steps=T, routes_frame=routes_frame
    )
    assert "/factory/floor/transit" in entity_paths(path)
    assert "/factory/floor/vehicles" not in entity_paths(path)
    pos = rows(path, "/factory/floor/transit", "Points2D:positions")
    cls = (
        rows(path, "/factory/floor/transit", "Points2D:class_ids")
        .column("Points2D:class_ids")
        .to_pylist()
    )
    assert pos.num_rows == T * SPS + 1
    tau = sim_seconds(pos)
    xy = pos.column("Points2D:positions").to_pylist()
    counts = np.array([len(v) for v in xy])
    visible = ((tau > 3) & (tau < 6)).astype(int) + ((tau > 5) & (tau < 8)).astype(int)
    np.testing.assert_array_equal(counts, visible)
    p = cyc4.positions
    i4 = int(np.flatnonzero(tau == 4.0)[0])
    np.testing.assert_allclose(xy[i4][0], p[0] + (p[1] - p[0]) / 3, atol=1e-5)  # 1/3 of route 1
    assert cls[i4] == [1]  # loaded
    i7 = int(np.flatnonzero(tau == 7.0)[0])
    np.testing.assert_allclose(xy[i7][0], p[1] + 2 * (p[2] - p[1]) / 3, atol=1e-5)  # 2/3 of route 2
    assert cls[i7] == [2]  # virtual


def test_explicit_delays_override_the_factory(tmp_path, cyc4, routes_frame):
    path = tmp_path / "agg0.rrd"
    record_run(
        path,
        factory=cyc4,
        levels=synthetic_levels(T, 8),
        steps=T,
        routes_frame=routes_frame,
        delays=[0] * 4,
    )
    pos = rows(path, "/factory/floor/transit", "Points2D:positions")
    counts = np.array([len(v) for v in pos.column("Points2D:positions").to_pylist()])
    assert counts.sum() == 2 * (SPS - 1)  # delay 0: visible only inside the dispatch step


# ---------------------------------------------------------------------- file handling and errors
def test_write_is_atomic_and_a_failure_keeps_the_old_file(tmp_path, cyc4, monkeypatch):
    path = tmp_path / "run.rrd"
    path.write_bytes(b"old")
    import swarmsim.recording.record as record

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(record, "log_floor", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        record_run(path, factory=cyc4, levels=synthetic_levels(T, 8), steps=T)
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"]


def test_rerun_off_is_an_error_not_an_empty_file(tmp_path, cyc4, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    with pytest.raises(RecordingError, match="RERUN"):
        record_run(tmp_path / "x.rrd", factory=cyc4, levels=synthetic_levels(T, 8), steps=T)
    assert not (tmp_path / "x.rrd").exists()


def test_no_viewer_unless_spawn(tmp_path, cyc4, monkeypatch):
    import subprocess

    calls = []
    monkeypatch.setattr(subprocess, "Popen", lambda cmd, **kw: calls.append(cmd))
    record_run(tmp_path / "a.rrd", factory=cyc4, levels=synthetic_levels(T, 8), steps=T)
    assert calls == []
    record_run(tmp_path / "b.rrd", factory=cyc4, levels=synthetic_levels(T, 8), steps=T, spawn=True)
    assert (
        len(calls) == 1
        and calls[0][-1] == str(tmp_path / "b.rrd")
        and calls[0][1:3] == ["-m", "rerun"]
    )


def test_fresh_recording_id_and_stored_blueprint(tmp_path, cyc4):
    ids = []
    for name in ("a.rrd", "b.rrd"):
        record_run(tmp_path / name, factory=cyc4, levels=synthetic_levels(T, 8), steps=T)
        reader = RrdReader(tmp_path / name)
        (entry,) = reader.recordings()
        assert entry.application_id == "swarmsim"
        assert len(reader.blueprints()) == 1  # the default blueprint is in the file
        ids.append(str(uuid.UUID(entry.recording_id)))
    assert ids[0] != ids[1]


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"levels": np.zeros((T, 8))}, "levels.shape"),
        ({"levels": np.full((T + 1, 8), np.nan)}, "levels[0, 0]"),
        ({"steps": 0}, "steps"),
        ({"samples_per_step": 0}, "samples_per_step"),
        (
            {"routes_frame": pd.DataFrame({"step": [0], "route": [9], "u_c": [0.0], "u_a": [0.0]})},
            "route",
        ),
        ({"routes_frame": pd.DataFrame({"step": [0], "route": [1]})}, "columns"),
        (
            {
                "routes_frame": pd.DataFrame(
                    {"replicate": [0, 1], "step": 0, "route": 1, "u_c": 0.0, "u_a": 0.0}
                )
            },
            "replicate",
        ),
        (
            {
                "segments_frame": pd.DataFrame(
                    [(1, 0.0, float(T), "parked", 0, 0.0, 0.0, 0.0, 0.0)],
                    columns=["vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by"],
                )
            },
            "state",
        ),
        (
            {"events_frame": pd.DataFrame({"time": [1.0], "kind": ["earthquake"], "text": ["x"]})},
            "kind",
        ),
        (
            {"events_frame": pd.DataFrame({"time": [99.0], "kind": ["repair"], "text": ["x"]})},
            "time",
        ),
        ({"routes_frame": "ROUTES", "delays": [1, 2.5, 1, 1]}, "delays"),
        ({"routes_frame": "ROUTES", "delays": [1, 1]}, "delays"),
    ],
)
def test_bad_input_names_the_key(tmp_path, cyc4, routes_frame, kwargs, key):
    if isinstance(kwargs.get("routes_frame"), str):  # placeholder for the fixture
        kwargs = {**kwargs, "routes_frame": routes_frame}
    args = {"factory": cyc4, "levels": synthetic_levels(T, 8), "steps": T, **kwargs}
    with pytest.raises(RecordingError) as err:
        record_run(tmp_path / "bad.rrd", **args)
    assert err.value.key == key
    assert not (tmp_path / "bad.rrd").exists()


def test_batched_series_equal_per_entity_send_columns(tmp_path):
    """``send_scalar_series`` (one record batch for many entities) writes what one
    ``SeriesLines`` log and one ``send_columns`` per entity would: names, steps, sim_time
    and values, entity by entity."""
    from swarmsim.recording.record import send_scalar_series

    entities = ["/buffers/pp1/input", "/buffers/pp1/output", "/stability/V"]
    names = ["PP a input", "PP a output", "V"]
    values = np.array([[1.5, -2.0, 7.0], [2.5, 0.0, 8.0], [3.5, 4.25, 9.0]])
    step = np.arange(3)

    def record(path, batched):
        rec = rr.RecordingStream("swarmsim-test", recording_id=uuid.uuid4())
        rec.set_log_time_enabled(False)
        rec.save(path)
        if batched:
            send_scalar_series(rec, entities, names, values, step, 0.5)
        else:
            times = [
                rr.TimeColumn("step", sequence=step),
                rr.TimeColumn("sim_time", duration=step * 0.5),
            ]
            for k, entity in enumerate(entities):
                rec.log(entity, rr.SeriesLines(names=names[k]), static=True, strict=True)
                rec.send_columns(
                    entity, indexes=times, columns=rr.Scalars.columns(scalars=values[:, k])
                )
        rec.disconnect()

    def content(path):
        out = {}
        for entity in entities:
            t = rows(path, entity, "Scalars:scalars")
            (static,) = RrdReader(path).stream().filter(content=entity, is_static=True).to_chunks()
            label = pa.Table.from_batches([static.to_record_batch()])
            out[entity] = (
                t.column("step").to_pylist(),
                sim_seconds(t).tolist(),
                t.column("Scalars:scalars").to_pylist(),
                label.column("SeriesLines:names").to_pylist(),
            )
        return out

    record(tmp_path / "cols.rrd", batched=False)
    record(tmp_path / "batch.rrd", batched=True)
    got = content(tmp_path / "batch.rrd")
    assert got == content(tmp_path / "cols.rrd")
    # by hand, so that two equally wrong recordings cannot pass
    assert got["/buffers/pp1/output"] == (
        [0, 1, 2],
        [0.0, 0.5, 1.0],
        [[-2.0], [0.0], [4.25]],
        [["PP a output"]],
    )
    with pytest.raises(ValueError, match="send_scalar_series"):
        send_scalar_series(rr.RecordingStream("x"), entities[:2], names, values, step, 1.0)


def given_tracks(n_ticks: int, n_vehicles: int = 3, seed: int = 0):
    from swarmsim.recording.motion import VehicleTracks

    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return VehicleTracks(
        ids=np.arange(10, 10 + n_vehicles),
        xy=rng.uniform(0, 5, (n_ticks, n_vehicles, 2)).astype(np.float32),
        state=rng.integers(0, 5, (n_ticks, n_vehicles)).astype(np.uint16),
    )


def test_vehicle_tracks_are_drawn_as_given(tmp_path, cyc4, trips):
    """Tracks sampled at the ticks by the caller are drawn as given (the trips still give
    the lost dispatches to the event log)."""
    tracks = given_tracks(T * SPS + 1)
    path = tmp_path / "tracks.rrd"
    args = {"factory": cyc4, "levels": synthetic_levels(T, 8), "steps": T}
    record_run(path, **args, trips_frame=trips, vehicle_tracks=tracks, samples_per_step=SPS)
    xy, cls, tau, _ = vehicle_positions(path)
    np.testing.assert_array_equal(xy, tracks.xy)
    np.testing.assert_array_equal(cls, tracks.state)
    np.testing.assert_allclose(tau, np.arange(T * SPS + 1) / SPS)


@pytest.mark.parametrize(
    "tracks, key",
    [
        ("positions", "vehicle_tracks"),
        (given_tracks(T * 4), "vehicle_tracks.xy.shape"),  # one tick short
        (given_tracks(T * 2 + 1), "vehicle_tracks.xy.shape"),  # another rate
    ],
)
def test_bad_vehicle_tracks_name_the_key(tmp_path, cyc4, tracks, key):
    args = {"factory": cyc4, "levels": synthetic_levels(T, 8), "steps": T}
    with pytest.raises(RecordingError) as err:
        record_run(tmp_path / "bad.rrd", **args, vehicle_tracks=tracks, samples_per_step=4)
    assert err.value.key == key
    assert not (tmp_path / "bad.rrd").exists()


@pytest.mark.parametrize("field", ["ids", "xy", "state"])
def test_bad_vehicle_track_values_name_the_key(tmp_path, cyc4, field):
    import dataclasses

    good = given_tracks(T * 4 + 1)
    bad = getattr(good, field).copy()
    if field == "ids":
        bad[2] = bad[0]  # a vehicle twice
    elif field == "xy":
        bad[5, 1, 0] = np.nan
    else:
        bad[7, 2] = 7  # no such state
    args = {"factory": cyc4, "levels": synthetic_levels(T, 8), "steps": T}
    with pytest.raises(RecordingError) as err:
        record_run(
            tmp_path / "bad.rrd", **args, vehicle_tracks=dataclasses.replace(good, **{field: bad})
        )
    assert err.value.key == f"vehicle_tracks.{field}"
    # the same tracks with good values are accepted
    record_run(tmp_path / "good.rrd", **args, vehicle_tracks=good)


def test_tracks_from_samples_maps_states_by_name():
    from swarmsim.recording.floor import STATES
    from swarmsim.recording.motion import tracks_from_samples
    from swarmsim.vehicles.positions import POSITION_STATES, PositionSamples

    codes = np.arange(len(POSITION_STATES))[None, :]
    s = PositionSamples(
        times=np.zeros(1),
        vehicles=np.arange(codes.size),
        x=np.ones(codes.shape),
        y=np.full(codes.shape, 2.0),
        state=codes,
        route=np.zeros(codes.shape, dtype=np.int32),
    )
    tr = tracks_from_samples(s)
    assert [STATES[k] for k in tr.state[0]] == list(POSITION_STATES)
    assert tr.xy.dtype == np.float32 and tr.xy[0, 0].tolist() == [1.0, 2.0]


@pytest.mark.parametrize(
    "column, value",
    [
        ("state", "parked"),
        ("t1", np.nan),
        ("ax", np.inf),
        ("vehicle", -1),
        ("t1", -1.0),  # ends before it starts
        ("t0", 2.5),  # a gap after the first segment, which ends at 2
    ],
)
def test_bad_segments_name_the_column(tmp_path, cyc4, column, value):
    from swarmsim.vehicles.positions import segments_frame

    seg = np.array([[0.0, 2.0, 1, 1, 0.0, 0.0, 1.0, 0.0], [2.0, T, 0, 0, 1.0, 0.0, 1.0, 0.0]])
    frame = segments_frame([seg])
    if column == "t0":
        frame = frame.iloc[::-1].reset_index(drop=True)  # row 0 is the second segment
    args = {"factory": cyc4, "levels": synthetic_levels(T, 8), "steps": T}
    record_run(tmp_path / "good.rrd", **args, segments_frame=frame)  # the frame is valid
    bad = frame.astype({"state": str}) if column == "state" else frame.copy()
    bad.loc[0, column] = value
    with pytest.raises(RecordingError) as err:
        record_run(tmp_path / "bad.rrd", **args, segments_frame=bad)
    assert (err.value.source, err.value.key) == ("segments", column)
    assert not (tmp_path / "bad.rrd").exists()


def test_recording_error_pickles_with_its_fields():
    """A RecordingError raised in another process (e.g. a worker) arrives whole."""
    import pickle

    err = RecordingError("trips.parquet", "kind", "teleport", "one of loaded, empty")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is RecordingError and str(back) == str(err)
    assert (back.source, back.key, back.value, back.allowed) == (
        "trips.parquet",
        "kind",
        "teleport",
        "one of loaded, empty",
    )
