"""End to end: recordings of real runs of the aggregate model, and ``swarmsim run --rerun``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from rrd_helpers import record_vehicle_tables
from rrd_helpers import rrd_table as table

from swarmsim.aggregate import simulate_aggregate
from swarmsim.cli.main import main
from swarmsim.recording import record_run
from swarmsim.scenario.builtin import resolve_scenario
from swarmsim.scenario.loader import load_scenario

STEPS = 160  # past the paper's disturbance at step 150


pytestmark = pytest.mark.usefixtures("strict_rerun")


def net_transit_points(path) -> np.ndarray:
    """Loaded minus virtual transit points on the floor at each whole step of sim time."""
    t = table(path, "/factory/floor/transit", "Points2D:class_ids")
    tau = t.column("sim_time").cast(pa.int64()).to_numpy() / 1e9
    cls = t.column("Points2D:class_ids").to_pylist()
    return np.array(
        [
            sum(1 if c == 1 else -1 for c in row)
            for row, x in zip(cls, tau, strict=True)
            if x == int(x)
        ]
    )


@pytest.mark.parametrize("case", ["paper/case-2-3", "paper/case-3-2"])
def test_transit_points_match_the_models_material_in_transit(tmp_path, case):
    """At every step, loaded minus virtual points on the floor equal the aggregate model's
    own count of units in transit (fixed delay 5, and delays drawn per route in 8..12)."""
    scenario = load_scenario(resolve_scenario(case))
    res = simulate_aggregate(scenario, 1, steps=STEPS, detail=(0,))
    routes = res.routes_frame()
    path = tmp_path / "agg.rrd"
    record_run(
        path,
        factory=scenario.factory,
        levels=res.levels[0],
        steps=STEPS,
        routes_frame=routes,
        delays=res.route_delays,
    )
    net = net_transit_points(path)
    assert net.shape == (STEPS + 1,)
    np.testing.assert_array_equal(net, np.rint(res.in_transit[0]).astype(int))
    assert np.abs(res.in_transit[0]).max() > 0  # the check is not vacuous
    levels = (
        table(path, "/buffers/pp4/output", "Scalars:scalars").column("Scalars:scalars").to_pylist()
    )
    for s in (0, 150, STEPS):
        assert levels[s] == [res.levels[0, s, 7]]


def test_swarmsim_run_with_rerun(tmp_path):
    out, rrd = tmp_path / "res", tmp_path / "run.rrd"
    args = ["run", "paper/case-2-3", "--steps", str(STEPS), "--replicates", "2", "--out", str(out)]
    assert main([*args, "--rerun", str(rrd), "--replicate", "1", "-q"]) == 0
    traj = pd.read_parquet(out / "trajectories.parquet")
    rep1 = traj[
        (traj["replicate"] == 1) & (traj["pp"] == 2) & (traj["buffer"] == "input")
    ].sort_values("step")
    vals = table(rrd, "/buffers/pp2/input", "Scalars:scalars").column("Scalars:scalars").to_pylist()
    assert len(vals) == STEPS + 1
    for s in (0, 100, STEPS):
        assert vals[s] == [rep1["level"].iloc[s]]
    ev = table(rrd, "/events", "TextLog:text")
    assert ev.column("step").to_pylist() == [150]
    assert "disturbance" in ev.column("TextLog:text")[0].as_py()[0]


def test_transit_check_fails_with_a_delay_one_step_off(tmp_path):
    """The comparison above can fail: recorded with each delay one step too long, the points
    on the floor no longer match the model's material in transit."""
    scenario = load_scenario(resolve_scenario("paper/case-2-3"))
    res = simulate_aggregate(scenario, 1, steps=60, detail=(0,))
    path = tmp_path / "off.rrd"
    record_run(
        path,
        factory=scenario.factory,
        levels=res.levels[0],
        steps=60,
        routes_frame=res.routes_frame(),
        delays=res.route_delays + 1,
    )
    net = net_transit_points(path)
    assert not np.array_equal(net, np.rint(res.in_transit[0]).astype(int))


def _seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


@pytest.mark.parametrize("mode", ["aggregate", "physical"])
def test_vehicle_level_run_recorded(tmp_path, mode):
    """A real vehicle-level run (breakdowns on in physical mode): buffers equal its levels,
    every vehicle lies on a route segment, on the straight line of one of its empty trips,
    or at a PP, and its lost dispatches and breakdowns are in the event log."""
    from swarmsim.vehicles import VehicleConfig, simulate_vehicles

    sc = load_scenario(resolve_scenario("paper/case-2-3"))
    table_ = {"mode": mode, "position_interval": 0.25}
    if mode == "physical":
        table_ |= {"fleet": 12, "breakdowns": {"mtbf": 40, "mttr": 5}}
    cfg = VehicleConfig.from_table(table_, source="test", factory=sc.factory)
    res = simulate_vehicles(sc, 1, steps=60, config=cfg)
    tabs = res.tables()
    path = tmp_path / "veh.rrd"
    record_vehicle_tables(path, sc.factory, tabs, 60)
    vals = (
        table(path, "/buffers/pp3/output", "Scalars:scalars").column("Scalars:scalars").to_pylist()
    )
    for s in (0, 30, 60):
        assert vals[s] == [res.levels[0, s, 5]]
    pos = table(path, "/factory/floor/vehicles", "Points2D:positions")
    assert pos.num_rows == 60 * 4 + 1
    xy = np.array(pos.column("Points2D:positions").to_pylist(), dtype=float).reshape(-1, 2)
    p = sc.factory.positions
    pairs = {(int(s), int(d)) for s, d in sc.factory.routes}
    trips = tabs["trips"]
    empty = trips[trips["kind"].astype(str) == "empty"]
    pairs |= {
        (int(o) - 1, int(d) - 1) for o, d in zip(empty["origin"], empty["destination"], strict=True)
    }
    dist = np.min([_seg_distance(xy, p[a], p[b]) for a, b in pairs], axis=0)
    dist = np.minimum(dist, np.min(np.linalg.norm(xy[:, None] - p[None], axis=2), axis=1))
    assert dist.max() <= 1e-4
    # and on its own route: each point on the segment of the route positions.parquet gives
    # that vehicle at that tick (route 0, waiting or an empty leg, is checked above only)
    frame = tabs["positions"].sort_values(["time", "vehicle"])
    n_veh = frame["vehicle"].nunique()
    route = frame["route"].to_numpy().reshape(-1, n_veh).ravel()
    src, dst = sc.factory.route_source, sc.factory.route_dest
    on = route > 0
    k = route[on] - 1
    a, b = p[src[k]], p[dst[k]]
    ab = b - a
    s_ = np.clip(np.einsum("ij,ij->i", xy[on] - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    own = np.linalg.norm(xy[on] - (a + s_[:, None] * ab), axis=1)
    assert on.mean() > 0.05 and own.max() <= 1e-4  # not vacuous: 14-40% of the samples move
    kinds = set(tabs["events"]["kind"].astype(str))
    ev = table(path, "/events", "TextLog:text") if len(tabs["events"]) else None
    if ev is not None:
        # lost dispatches are in events.parquet already: the trips' lost rows add nothing
        assert ev.num_rows == len(tabs["events"])
        text = " ".join(v[0] for v in ev.column("TextLog:text").to_pylist())
        for kind in kinds:
            assert f"[{kind}]" in text
    if mode == "physical":
        assert "breakdown" in kinds  # the run exercised breakdowns
        cls = np.array(
            table(path, "/factory/floor/vehicles", "Points2D:class_ids").column(1 + 1).to_pylist()
        )
        assert (cls == 4).any()  # some vehicle is drawn broken


def test_swarmsim_run_vehicle_level_with_rerun(tmp_path):
    out, rrd = tmp_path / "res", tmp_path / "veh.rrd"
    args = ["run", "paper/case-2-3", "--model", "vehicle", "--steps", "40", "--out", str(out)]
    assert main([*args, "--rerun", str(rrd), "-q"]) == 0
    pos = table(rrd, "/factory/floor/vehicles", "Points2D:positions")
    assert pos.num_rows == 40 * 4 + 1
    written = pd.read_parquet(out / "positions.parquet").sort_values(["time", "vehicle"])
    n_vehicles = written["vehicle"].nunique()
    assert {len(v) for v in pos.column("Points2D:positions").to_pylist()} == {n_vehicles}
    # positions.parquet keeps the scenario's interval (one step); the recording samples the
    # vehicles' motion itself, 4 times a step, and agrees with the file where both sample
    assert np.unique(np.diff(np.unique(written["time"]))).tolist() == [1.0]
    got = np.array(pos.column("Points2D:positions").to_pylist(), dtype=float)
    want = written[["x", "y"]].to_numpy().reshape(41, n_vehicles, 2)
    np.testing.assert_allclose(got[::4], want, atol=1e-4)  # float32 in the recording
    assert np.abs(got[1::4] - got[::4][:-1]).max() > 0  # and moves in between


def test_swarmsim_rerun_draws_the_segments_exactly(tmp_path):
    """`swarmsim rerun DIR` samples the vehicles from segments.parquet: its recording is the
    one `swarmsim run --rerun` made, entity by entity, without reading positions.parquet."""
    out = tmp_path / "res"
    args = ["run", "paper/case-2-3", "--model", "vehicle", "--mode", "physical", "--fleet", "20"]
    args += ["--steps", "80", "--out", str(out), "-q"]
    assert main([*args, "--rerun", str(tmp_path / "run.rrd")]) == 0
    (out / "positions.parquet").unlink()  # not needed
    assert main(["rerun", str(out), "--out", str(tmp_path / "dir.rrd"), "-q"]) == 0
    a, b = recorded_content(tmp_path / "run.rrd"), recorded_content(tmp_path / "dir.rrd")
    assert a.keys() == b.keys() and ("/factory/floor/vehicles", False, "Points2D:positions") in a
    assert [k for k in a if not a[k].equals(b[k])] == []


def test_rerun_is_imported_only_when_a_recording_is_asked_for(tmp_path):
    """`import swarmsim`, the command line and `swarmsim run` without --rerun never import
    rerun (about half a second); `swarmsim run --rerun` does, in its own process."""
    import subprocess
    import sys

    run = ["run", "paper/case-1", "--steps", "5", "-q", "--out"]
    code = (
        "import sys, swarmsim, swarmsim.cli.run\n"
        "from swarmsim.cli.main import build_parser, main\n"
        "from swarmsim.recording import RecordingError\n"
        "build_parser()\n"
        f"assert main({[*run, str(tmp_path / 'a')]!r}) == 0\n"
        "print('rerun' in sys.modules)\n"
        f"assert main({[*run, str(tmp_path / 'b'), '--rerun', str(tmp_path / 'b.rrd')]!r}) == 0\n"
        "print('rerun' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "True"]
    assert (tmp_path / "b.rrd").is_file()


def recorded_content(path) -> dict[tuple[str, bool, str], pa.Table]:
    """Every ``(entity, is_static, component)`` of a recording as one Arrow table with its
    time columns, sorted by ``sim_time`` (rerun's row ids left out: they differ per run)."""
    parts: dict[tuple[str, bool, str], list[pa.Table]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        batch = chunk.to_record_batch()
        times = [n for n in ("step", "sim_time") if n in batch.schema.names]
        for name in batch.schema.names:
            if name in times or name.startswith("rerun.controls"):
                continue
            key = (chunk.entity_path, chunk.is_static, name)
            parts.setdefault(key, []).append(pa.Table.from_batches([batch.select([*times, name])]))
    out = {}
    for key, tables in parts.items():
        t = pa.concat_tables(tables)
        out[key] = t.sort_by("sim_time") if "sim_time" in t.column_names else t
    return out


def test_a_recording_that_fails_exits_2_and_leaves_no_rrd(tmp_path):
    """With RERUN=off rerun writes nothing: the RecordingError reaches the command, which
    exits 2 naming it; the run's results stay, and neither the .rrd nor the folders made
    for it are left."""
    import os
    import subprocess
    import sys

    out, rrd = tmp_path / "res", tmp_path / "new" / "deeper" / "veh.rrd"
    cli = [sys.executable, "-m", "swarmsim.cli.main", "run", "paper/case-2-3", "--model"]
    cli += ["vehicle", "--steps", "20", "--out", str(out), "--rerun", str(rrd), "-q"]
    run = subprocess.run(
        cli, capture_output=True, text=True, timeout=300, env={**os.environ, "RERUN": "off"}
    )
    assert run.returncode == 2, run.stderr
    assert "swarmsim: error: rerun: RERUN = 'off': unset (recording is disabled)" in run.stderr
    assert (out / "trajectories.parquet").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_an_unusable_rerun_target_is_refused_before_the_run(tmp_path, capsys):
    """`--rerun` naming a directory, or a path under a file, fails at once (exit 2), not
    after the whole simulation; nothing is written."""
    (tmp_path / "a_file").write_text("")
    for target in (tmp_path, tmp_path / "a_file" / "x.rrd"):
        args = ["run", "paper/case-1", "--out", str(tmp_path / "res"), "--rerun", str(target)]
        assert main(args) == 2
        assert f"swarmsim run: --rerun = '{target}'" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
    # the results directory itself, not there yet: it would be one when the recording starts
    res = tmp_path / "res"
    for same in (res, tmp_path / "res" / ".." / "res"):
        assert main(["run", "paper/case-1", "--out", str(res), "--rerun", str(same)]) == 2
        assert "the results directory; name a file" in capsys.readouterr().err
    # nor one of its files, which the recording would replace
    for name in ("summary.json", "trajectories.parquet", "segments.parquet"):
        assert main(["run", "paper/case-1", "--out", str(res), "--rerun", str(res / name)]) == 2
        assert "a file of the results directory; name another" in capsys.readouterr().err
    assert not res.exists()


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--replicate", "0"], "--replicate"),
        (["--samples-per-step", "8"], "--samples-per-step"),
        (["--spawn", "--replicate", "1"], "--replicate, --spawn"),
    ],
)
def test_recording_options_without_rerun_are_an_error(tmp_path, capsys, extra, named):
    """They would otherwise be ignored without a word (no recording, no viewer)."""
    out = tmp_path / "res"
    assert main(["run", "paper/case-1", "-R", "2", "--out", str(out), *extra]) == 2
    assert f"swarmsim: error: {named}: apply with --rerun FILE.rrd only" in capsys.readouterr().err
    assert not out.exists()


def _off_the_floor_plan(xy: np.ndarray, factory, trips: pd.DataFrame) -> np.ndarray:
    """Distance (m) of each point from the nearest route segment, straight line of an empty
    trip, or PP: where a vehicle may be."""
    p = factory.positions
    pairs = {(int(s), int(d)) for s, d in factory.routes}
    empty = trips[trips["kind"].astype(str) == "empty"]
    pairs |= {
        (int(o) - 1, int(d) - 1) for o, d in zip(empty["origin"], empty["destination"], strict=True)
    }
    dist = np.min([_seg_distance(xy, p[a], p[b]) for a, b in pairs], axis=0)
    return np.minimum(dist, np.min(np.linalg.norm(xy[:, None] - p[None], axis=2), axis=1))


def test_swarmsim_run_rerun_vehicles_lie_on_the_floor_plan_at_every_tick(tmp_path):
    """`swarmsim run --rerun` samples the vehicles' segments itself, 4 times a step: every
    point of every tick (not only the whole steps that positions.parquet holds) lies on a
    route, on an empty trip's line or at a PP, with breakdowns on."""
    text = (resolve_scenario("paper/case-2-3")).read_text()
    scenario = tmp_path / "veh.toml"
    scenario.write_text(
        text + '\n[vehicles]\nmode = "physical"\nfleet = 12\nbreakdowns = {mtbf = 40, mttr = 5}\n'
    )
    out, rrd = tmp_path / "res", tmp_path / "veh.rrd"
    args = ["run", str(scenario), "--model", "vehicle", "--steps", "60", "--out", str(out)]
    assert main([*args, "--rerun", str(rrd), "-q"]) == 0
    pos = table(rrd, "/factory/floor/vehicles", "Points2D:positions")
    xy = np.array(pos.column("Points2D:positions").to_pylist(), dtype=float)  # (ticks, V, 2)
    assert xy.shape[:2] == (60 * 4 + 1, 12)
    trips = pd.read_parquet(out / "trips.parquet")
    dist = _off_the_floor_plan(xy.reshape(-1, 2), load_scenario(scenario).factory, trips)
    assert dist.max() <= 1e-4  # float32 in the recording
    between = np.abs(xy[1::4] - xy[:-1:4]).max(axis=2) > 1e-3  # moved within a quarter step
    assert between.mean() > 0.05  # not vacuous: points between whole steps move
    cls = np.array(
        table(rrd, "/factory/floor/vehicles", "Points2D:class_ids").column(2).to_pylist()
    )
    assert (cls == 4).any()  # some vehicle is drawn broken


def test_a_run_that_fails_writing_its_results_leaves_no_recording(tmp_path, monkeypatch):
    """The recording is made only once the results are in place: when writing them fails,
    no .rrd is made and the earlier results stay as they were."""
    import swarmsim.cli.run as run_mod

    out, rrd = tmp_path / "res", tmp_path / "veh.rrd"
    args = ["run", "paper/case-2-3", "--model", "vehicle", "--steps", "30", "--out", str(out)]
    assert main([*args, "-q"]) == 0  # the earlier results
    before = _listing(out)
    real, calls = run_mod.write_parquet, []

    def failing(frame, target):
        calls.append(target)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(frame, target)

    monkeypatch.setattr(run_mod, "write_parquet", failing)
    assert main([*args, "-q", "--rerun", str(rrd)]) == 2  # one line naming the error
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]  # no .rrd, no temporary
    assert _listing(out) == before


def _listing(d) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_ctrl_c_while_recording_leaves_the_results_and_no_rrd(tmp_path, monkeypatch, capsys):
    """Interrupted halfway through the recording (the file is open and partly sent): exit
    130, the results are complete, and no .rrd or temporary file is left."""
    import rerun as rr

    out, rrd = tmp_path / "res", tmp_path / "run.rrd"
    real, sent = rr.RecordingStream.send_columns, []

    def interrupted(self, *args, **kwargs):
        sent.append(args)
        if len(sent) == 3:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "send_columns", interrupted)
    args = ["run", "paper/case-2-3", "--steps", "20", "--out", str(out), "-q"]
    assert main([*args, "--rerun", str(rrd)]) == 130
    assert len(sent) == 3  # it did stop in the middle of the recording
    assert "interrupted" in capsys.readouterr().err
    assert (out / "summary.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_a_recording_inside_the_results_directory(tmp_path):
    """`--rerun` may name a file inside `--out` (a subfolder too): it is written once the
    results directory is in place, and a later run replaces that directory whole."""
    out = tmp_path / "res"
    args = ["run", "paper/case-1", "--steps", "20", "--out", str(out), "-q"]
    for rrd in (out / "rec" / "run.rrd", out / "run.rrd"):  # a new results directory, then one
        assert main([*args, "--rerun", str(rrd)]) == 0
        assert table(rrd, "/buffers/pp1/input", "Scalars:scalars").num_rows == 21
        assert (out / "summary.json").is_file()
    assert not (out / "rec").exists()  # the second run replaced the first one's results
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_swarmsim_rerun_never_reads_positions_and_needs_the_segments(tmp_path, capsys):
    """The vehicles are drawn from segments.parquet: a broken positions.parquet does not
    matter; a vehicle-level directory without segments.parquet is an error naming it, and
    no .rrd is made."""
    out = tmp_path / "res"
    args = ["run", "paper/case-2-3", "--model", "vehicle", "--steps", "20"]
    assert main([*args, "--out", str(out), "-q"]) == 0
    (out / "positions.parquet").write_text("not parquet")
    assert main(["rerun", str(out), "--out", str(tmp_path / "a.rrd"), "-q"]) == 0
    (out / "segments.parquet").unlink()
    assert main(["rerun", str(out), "--out", str(tmp_path / "b.rrd"), "-q"]) == 2
    assert f"{out}: segments.parquet = None: a vehicle-level" in capsys.readouterr().err
    assert not (tmp_path / "b.rrd").exists()


def test_swarmsim_rerun_does_not_overwrite_a_result_file(tmp_path, capsys):
    """`swarmsim rerun DIR --out DIR/summary.json` would replace the run's summary with the
    recording: refused (exit 2) naming the option; the directory stays as it was."""
    out = tmp_path / "res"
    assert main(["run", "paper/case-1", "--steps", "5", "--out", str(out), "-q"]) == 0
    before = _listing(out)
    for name in ("summary.json", "routes.parquet"):
        assert main(["rerun", str(out), "--out", str(out / name), "-q"]) == 2
        assert "swarmsim rerun: --out = " in capsys.readouterr().err
    assert _listing(out) == before
    assert main(["rerun", str(out), "-q"]) == 0  # the default, DIR/recording.rrd, is fine
    assert (out / "recording.rrd").is_file()
