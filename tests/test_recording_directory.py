"""``record_directory`` and ``swarmsim rerun`` on results directories built by hand."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from scenario_tables import cycle_toml

from swarmsim.cli.main import main
from swarmsim.recording import RecordingError, record_directory

T = 12
N = 3
# The run was shortened with --steps 12, so the disturbance at step 40 falls outside it.
DISTURBANCES = """[[disturbances]]
step = 6
pp = 2
buffer = "output"
amount = -2.5
[[disturbances]]
step = 40
pp = 1
buffer = "input"
amount = 1.0
"""
SCENARIO = cycle_toml("hand-made", [1, 2, 3], [4, 5, 6], 0.3, 1, head="seed = 1", tail=DISTURBANCES)


pytestmark = pytest.mark.usefixtures("strict_rerun")


def level(rep: int, step: int, pp: int, buffer: str) -> float:
    """Level written to the hand-made trajectories: distinct per replicate/step/PP/buffer."""
    return 1000.0 * rep + 10.0 * pp + (buffer == "output") + 0.01 * step


@pytest.fixture
def result_dir(tmp_path):
    d = tmp_path / "res"
    d.mkdir()
    rows = [
        (r, s, p, b, level(r, s, p, b))
        for r in (0, 1)
        for s in range(T + 1)
        for p in range(1, N + 1)
        for b in ("input", "output")
    ]
    traj = pd.DataFrame(rows, columns=["replicate", "step", "pp", "buffer", "level"])
    traj["buffer"] = traj["buffer"].astype("category")
    traj.to_parquet(d / "trajectories.parquet")
    step = np.repeat(np.arange(T), N)
    route = np.tile(np.arange(1, N + 1), T)
    u_a = np.where((step == 2) & (route == 1), 1.0, 0.0)
    pd.DataFrame({"replicate": 0, "step": step, "route": route, "u_c": 0.5, "u_a": u_a}).to_parquet(
        d / "routes.parquet"
    )
    summary = {
        "scenario": "hand-made",
        "model": "aggregate",
        "replicates": 2,
        "seed": 1,
        "steps": T,
        "wall_s": 0.0,
        "design": {"routes": [[1, 2], [2, 3], [3, 1]], "delays": [1, 1, 1]},
    }
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "scenario.toml").write_text(SCENARIO)
    return d


def scalar_rows(path, entity):
    chunks = (
        RrdReader(path)
        .stream()
        .filter(content=entity, is_static=False, components="Scalars:scalars")
        .to_chunks()
    )
    t = pa.concat_tables(
        [
            pa.Table.from_batches([c.to_record_batch()]).select(["step", "Scalars:scalars"])
            for c in chunks
        ]
    )
    t = t.sort_by("step")
    return t.column("step").to_pylist(), [v[0] for v in t.column("Scalars:scalars").to_pylist()]


def texts(path):
    chunks = (
        RrdReader(path)
        .stream()
        .filter(content="/events", is_static=False, components="TextLog:text")
        .to_chunks()
    )
    t = pa.concat_tables(
        [
            pa.Table.from_batches([c.to_record_batch()]).select(["step", "TextLog:text"])
            for c in chunks
        ]
    )
    return list(
        zip(
            t.column("step").to_pylist(),
            [v[0] for v in t.column("TextLog:text").to_pylist()],
            strict=True,
        )
    )


@pytest.mark.parametrize("replicate", [0, 1])
def test_buffers_equal_trajectories_at_chosen_steps(result_dir, tmp_path, replicate):
    out = record_directory(result_dir, tmp_path / "r.rrd", replicate=replicate)
    for pp, buffer in ((1, "input"), (3, "output")):
        steps, vals = scalar_rows(out, f"/buffers/pp{pp}/{buffer}")
        assert steps == list(range(T + 1))
        for s in (0, 5, T):
            assert vals[s] == level(replicate, s, pp, buffer)


def test_disturbances_from_the_scenario_become_events(result_dir, tmp_path):
    out = record_directory(result_dir, tmp_path / "r.rrd")
    ev = texts(out)
    assert len(ev) == 1  # the one at step 40 is after the run's last step
    assert ev[0][0] == 6 and "-2.5" in ev[0][1] and "PP 2 output" in ev[0][1]


def test_aggregate_transit_uses_summary_delays(result_dir, tmp_path):
    out = record_directory(result_dir, tmp_path / "r.rrd", samples_per_step=2)
    chunks = (
        RrdReader(out)
        .stream()
        .filter(content="/factory/floor/transit", is_static=False)
        .to_chunks()
    )
    t = pa.concat_tables(
        [
            pa.Table.from_batches([c.to_record_batch()]).select(["sim_time", "Points2D:positions"])
            for c in chunks
        ]
    ).sort_by("sim_time")
    counts = [len(v) for v in t.column("Points2D:positions").to_pylist()]
    # dispatched at step 2 with delay 1: visible for 2 < tau < 4, i.e. at tau = 2.5, 3, 3.5
    assert counts == [0] * 5 + [1, 1, 1] + [0] * (2 * T + 1 - 8)


def test_replicate_without_route_detail_still_records(result_dir, tmp_path):
    out = record_directory(result_dir, tmp_path / "r1.rrd", replicate=1)
    paths = set(RrdReader(out).store().schema().entity_paths())
    assert "/buffers/pp3/output" in paths
    assert not any(p.startswith("/routes/") for p in paths)  # routes.parquet holds replicate 0 only


def test_missing_replicate_is_an_error(result_dir, tmp_path):
    with pytest.raises(RecordingError, match=r"replicate = 5.*\[0, 1\]"):
        record_directory(result_dir, tmp_path / "r.rrd", replicate=5)


def test_routes_that_disagree_with_the_scenario_are_an_error(result_dir, tmp_path):
    summary = json.loads((result_dir / "summary.json").read_text())
    summary["design"]["routes"] = [[1, 3], [3, 2], [2, 1]]
    (result_dir / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(RecordingError, match=r"design\.routes"):
        record_directory(result_dir, tmp_path / "r.rrd")


def test_cli_writes_the_recording(result_dir, tmp_path, capsys):
    out = tmp_path / "cli.rrd"
    assert main(["rerun", str(result_dir), "--out", str(out), "--replicate", "1"]) == 0
    assert f"rerun {out}" in capsys.readouterr().out
    _, vals = scalar_rows(out, "/buffers/pp2/input")
    assert vals[7] == level(1, 7, 2, "input")


def test_cli_default_output_and_errors(result_dir, tmp_path, capsys):
    assert main(["rerun", str(result_dir), "-q"]) == 0
    assert (result_dir / "recording.rrd").stat().st_size > 0
    assert capsys.readouterr().out == ""
    assert main(["rerun", str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarmsim: error:") and "nowhere" in err
    assert not (tmp_path / "x.rrd").exists()
    (result_dir / "trajectories.parquet").unlink()
    assert main(["rerun", str(result_dir), "--out", str(tmp_path / "x.rrd")]) == 2
    assert "trajectories.parquet" in capsys.readouterr().err


def test_stub_scenario_copy_falls_back_to_the_summary_routes(result_dir, tmp_path):
    """A built-in scenario run writes a comment-only scenario.toml; without a usable
    ``source`` the factory is rebuilt from ``design.routes``."""
    (result_dir / "scenario.toml").write_text("# scenario hand-made from <builtin:gone>\n")
    out = record_directory(result_dir, tmp_path / "r.rrd")
    paths = set(RrdReader(out).store().schema().entity_paths())
    assert {"/factory/graph", "/buffers/pp3/output"} <= paths
    assert "/events" not in paths  # the disturbances were in the scenario file only


def test_tables_in_memory_are_used_instead_of_the_files(result_dir, tmp_path):
    """``tables=`` frames replace the files of the same name (here a trajectories frame whose
    levels differ from the file's by +0.5); names that are not result files are an error."""
    traj = pd.read_parquet(result_dir / "trajectories.parquet")
    shifted = traj.assign(level=traj["level"] + 0.5)
    out = record_directory(result_dir, tmp_path / "mem.rrd", tables={"trajectories": shifted})
    _, vals = scalar_rows(out, "/buffers/pp1/input")
    assert vals[5] == level(0, 5, 1, "input") + 0.5
    _, from_disk = scalar_rows(
        record_directory(result_dir, tmp_path / "disk.rrd"), "/buffers/pp1/input"
    )
    assert from_disk[5] == level(0, 5, 1, "input")
    with pytest.raises(RecordingError, match="tables"):
        record_directory(result_dir, tmp_path / "bad.rrd", tables={"trajectory": traj})


@pytest.mark.parametrize("name", ["trajectories", "routes"])
def test_a_corrupt_result_file_is_an_error_naming_it(result_dir, tmp_path, name):
    (result_dir / f"{name}.parquet").write_bytes(b"not parquet")
    with pytest.raises(RecordingError) as err:
        record_directory(result_dir, tmp_path / "r.rrd")
    assert (err.value.source, err.value.key) == (str(result_dir / f"{name}.parquet"), "parquet")
    assert not (tmp_path / "r.rrd").exists()


def test_a_bad_column_is_reported_against_the_file_it_came_from(result_dir, tmp_path):
    """record_run names its frames ("routes"); read from a directory, the file is named."""
    routes = pd.read_parquet(result_dir / "routes.parquet")
    routes.drop(columns="u_c").to_parquet(result_dir / "routes.parquet")
    with pytest.raises(RecordingError) as err:
        record_directory(result_dir, tmp_path / "r.rrd")
    assert (err.value.source, err.value.key) == (str(result_dir / "routes.parquet"), "columns")
    # the same frame given in memory keeps record_run's name for it
    with pytest.raises(RecordingError) as err:
        record_directory(
            result_dir, tmp_path / "r.rrd", tables={"routes": routes.drop(columns="u_c")}
        )
    assert err.value.source == "routes"


def test_many_replicates_are_listed_as_a_range(result_dir, tmp_path):
    traj = pd.read_parquet(result_dir / "trajectories.parquet")
    many = pd.concat([traj.assign(replicate=r) for r in range(30)], ignore_index=True)
    many.to_parquet(result_dir / "trajectories.parquet")
    with pytest.raises(
        RecordingError, match=r"replicate = 30: one of the replicates in the file: 0\.\.29$"
    ):
        record_directory(result_dir, tmp_path / "r.rrd", replicate=30)


def test_an_unusable_target_is_an_error_before_anything_is_read(result_dir, tmp_path, capsys):
    (tmp_path / "a_dir").mkdir()
    (tmp_path / "a_file").write_text("")
    for target, why in [("a_dir", "not a directory"), ("a_file/x.rrd", "a_file is a file")]:
        with pytest.raises(RecordingError, match=why) as err:
            record_directory(result_dir, tmp_path / target)
        assert (err.value.source, err.value.key) == ("record_directory", "rrd_path")
        assert main(["rerun", str(result_dir), "--out", str(tmp_path / target)]) == 2
        assert f"swarmsim rerun: --out = '{tmp_path / target}'" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_dir", "a_file", "res"]


def test_cli_notes_a_replicate_recorded_without_detail(result_dir, tmp_path, capsys):
    args = ["rerun", str(result_dir), "--out", str(tmp_path / "a.rrd")]
    assert main([*args, "--replicate", "1"]) == 0
    assert "note: replicate 1 kept no detail" in (out := capsys.readouterr().out)
    assert "detailed replicates: 0 (" in out
    assert main(args) == 0
    assert "note:" not in capsys.readouterr().out  # replicate 0 has its route signals
