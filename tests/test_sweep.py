"""Sweeps: the file format and its validation, outputs, reproducibility across executors,
failures that do not stop the other points, and the Python API."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import swarmsim.sweep
from swarmsim.cli.main import main
from swarmsim.errors import ScenarioError, SwarmsimError
from swarmsim.sweep import load_sweep, make_sweep, run_sweep
from swarmsim.sweep.executors import InlineExecutor

SWEEP = """
scenario = "paper/case-2-2"
replicates = 9
seed = 7
steps = 160
chunk = 4
detail = [0, 5]
[grid]
"control.gain" = [0.5, 0.75]
transport.delay = [3, 5]
[[points]]
"control.gain" = 1.0
"""


@pytest.fixture
def sweep_file(tmp_path: Path) -> Path:
    f = tmp_path / "sweep.toml"
    f.write_text(SWEEP)
    return f


def _files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` (relative path -> bytes); the manifest without its path."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != ".lock":
            out[str(p.relative_to(root))] = p.read_bytes()
    return out


# ---------------------------------------------------------------------- file format
def test_points_are_the_grid_product_then_the_explicit_points(sweep_file):
    spec = load_sweep(sweep_file)
    assert spec.keys == ("control.gain", "transport.delay")
    assert [p.overrides for p in spec.points] == [
        {"control.gain": 0.5, "transport.delay": 3},
        {"control.gain": 0.5, "transport.delay": 5},
        {"control.gain": 0.75, "transport.delay": 3},
        {"control.gain": 0.75, "transport.delay": 5},
        {"control.gain": 1.0},
    ]
    assert spec.points[1].scenario.control.gain == 0.5
    assert spec.points[2].scenario.transport.delays.tolist() == [3] * 6
    assert spec.chunks() == [(0, 4), (4, 4), (8, 1)]


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        (
            {"control.gain": [0.5, -1.0]},
            "sweep.toml, point 1: control.gain = -1.0: a finite number > 0",
        ),
        ({"control.gian": [0.5]}, "sweep.toml, point 0: control.gian = 0.5: unknown key"),
        ({"transport.delay": [3, 2.5]}, "sweep.toml, point 1: transport.delay = 2.5"),
        ({"flows[3].rate": [0.1]}, "sweep.toml, point 0: flows[3].rate = 0.1: flows has 2"),
        ({"control.gain": 0.5}, "sweep.toml: grid.control.gain = 0.5: a non-empty list"),
    ],
)
def test_a_bad_value_names_the_point_the_key_and_the_value(grid, message):
    with pytest.raises(ScenarioError) as err:
        make_sweep({"scenario": "paper/case-2-2", "replicates": 2, "grid": grid}, "sweep.toml")
    assert str(err.value).startswith(message)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"replicates": 0}, "replicates = 0: an integer >= 1"),
        ({"replicates": 2, "workers": 3}, "workers = 3: unknown key"),
        ({"replicates": 2, "fleet": 3}, 'fleet = 3: applies to model = "vehicle" only'),
        ({"replicates": 2, "reduce": "yes"}, "reduce = 'yes': true or false"),
        ({"replicates": 2, "detail": [2]}, "detail[1] = 2: an integer in 0..1"),
    ],
)
def test_bad_sweep_keys_are_named(table, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("(", r"\(")):
        make_sweep({"scenario": "paper/case-2-2", **table}, "sweep.toml")


def test_an_indexed_key_sets_one_entry_of_an_array_of_tables():
    spec = make_sweep(
        {"scenario": "paper/case-2-2", "replicates": 1, "grid": {"flows[2].rate": [-0.02]}}, "s"
    )
    assert [f.rate for f in spec.points[0].scenario.flows] == [0.05, -0.02]


# ---------------------------------------------------------------------- outputs
def test_outputs_and_point_equals_swarmsim_run(sweep_file, tmp_path):
    out = tmp_path / "out"
    res = run_sweep(load_sweep(sweep_file), out, workers=1)
    assert res.ok
    table = pd.read_csv(out / "points.csv")
    assert list(table.columns[:3]) == ["point", "control.gain", "transport.delay"]
    assert table["point"].tolist() == [0, 1, 2, 3, 4]
    # the explicit point keeps the scenario's own delay in the delay column
    assert table.loc[4, ["control.gain", "transport.delay"]].tolist() == [1.0, 5]
    for m in ("fluctuation", "spread_final", "mass_balance_error"):
        assert (table[f"{m}_ci_low"] <= table[f"{m}_mean"]).all()
        assert (table[f"{m}_mean"] <= table[f"{m}_ci_high"]).all()
    # a time to settle has its mean only where every replicate settled (tests/test_sweep_settling)
    settled = table["settling_step_settled_fraction"] == 1
    done = table.loc[settled]
    assert (done["settling_step_ci_low"] <= done["settling_step_mean"]).all()
    assert table.loc[~settled, "settling_step_mean"].isna().all()
    pd.testing.assert_frame_equal(pd.read_parquet(out / "points.parquet"), res.points)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["sweep"] == SWEEP and manifest["seed"] == 7
    assert [p["state"] for p in manifest["points"]] == ["done"] * 5
    assert manifest["swarmsim_version"] == swarmsim.__version__
    summary = json.loads((out / "points" / "2" / "summary.json").read_text())
    assert summary["overrides"] == {"control.gain": 0.75, "transport.delay": 3}
    # point 2 is `swarmsim run` of its scenario file with the same seed and replicates
    ran = tmp_path / "ran"
    rc = main(
        [
            "run", str(out / "points" / "2" / "scenario.toml"), "-R", "9", "--seed", "7",
            "--steps", "160", "--detail", "0", "5", "--out", str(ran), "--quiet",
        ]
    )  # fmt: skip
    assert rc == 0
    for name in ("trajectories", "routes"):
        pd.testing.assert_frame_equal(
            pd.read_parquet(out / "points" / "2" / f"{name}.parquet"),
            pd.read_parquet(ran / f"{name}.parquet"),
            check_exact=True,
        )
    other = pd.read_parquet(out / "points" / "3" / "trajectories.parquet")
    assert not other["level"].equals(pd.read_parquet(ran / "trajectories.parquet")["level"])


def test_the_same_outputs_on_every_executor_and_chunking(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    run_sweep(spec, tmp_path / "one", workers=1)
    run_sweep(spec, tmp_path / "two", workers=2)
    run_sweep(spec, tmp_path / "dask", dask="local")
    one = _files(tmp_path / "one")
    assert len(one) == 3 + 5 * 6  # manifest, points.csv, .parquet; 6 files per point
    assert _files(tmp_path / "two") == one
    assert _files(tmp_path / "dask") == one
    # another chunking: the same points (the manifest records the chunk size)
    rechunked = make_sweep(
        {**__import__("tomllib").loads(SWEEP), "chunk": 9}, str(sweep_file), text=SWEEP
    )
    run_sweep(rechunked, tmp_path / "nine", workers=1)
    nine = _files(tmp_path / "nine")
    assert nine.keys() == one.keys()
    assert {k for k in one if nine[k] != one[k]} == {"manifest.json"}


def test_another_seed_gives_other_outputs(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    other = make_sweep(
        {**__import__("tomllib").loads(SWEEP), "seed": 8}, str(sweep_file), text=SWEEP
    )
    run_sweep(spec, tmp_path / "a", workers=1)
    run_sweep(other, tmp_path / "b", workers=1)
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a["points/0/trajectories.parquet"] != b["points/0/trajectories.parquet"]


# ---------------------------------------------------------------------- failures
def test_a_failing_point_is_reported_and_the_others_finish(
    sweep_file, tmp_path, monkeypatch, capsys
):
    from swarmsim.sweep import runner

    real = runner.run_task

    def flaky(task):
        if task.point == 1 and task.chunk == 1:
            raise RuntimeError("worker lost")
        return real(task)

    monkeypatch.setattr(runner, "run_task", flaky)
    out = tmp_path / "out"
    rc = main(["sweep", str(sweep_file), "--out", str(out), "--workers", "1"])
    assert rc == 1
    err = capsys.readouterr().err
    assert (
        "point 1 (control.gain = 0.5, transport.delay = 5) failed: RuntimeError: worker lost" in err
    )
    table = pd.read_csv(out / "points.csv")
    assert table["state"].tolist() == ["done", "failed", "done", "done", "done"]
    assert not (out / "points" / "1").exists()
    # started again (the fault gone): only point 1 runs, and the sweep succeeds
    monkeypatch.setattr(runner, "run_task", real)
    before = (out / "points" / "0" / "point.json").stat().st_mtime_ns
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "1", "-q"]) == 0
    assert (out / "points" / "0" / "point.json").stat().st_mtime_ns == before
    assert pd.read_csv(out / "points.csv")["state"].tolist() == ["done"] * 5


def test_on_one_worker_each_point_is_written_before_the_next_one_runs(
    sweep_file, tmp_path, monkeypatch
):
    """``--workers 1`` runs each task when it is submitted (InlineExecutor): the tasks are
    then handed over one at a time, so that a point is written as soon as its chunks are
    done, in point order, and no more than one point's chunks are ever held (all submitted
    at once, every point was computed before the first was written, in a set's order)."""
    from swarmsim.sweep import runner
    from swarmsim.sweep.store import SweepStore

    log: list[tuple] = []
    real_task, real_write = runner.run_task, SweepStore.write_point

    def logged_task(task):
        log.append(("run", task.point, task.chunk))
        return real_task(task)

    def logged_write(self, point, *args, **kwargs):
        real_write(self, point, *args, **kwargs)
        log.append(("write", point.index))

    monkeypatch.setattr(runner, "run_task", logged_task)
    monkeypatch.setattr(SweepStore, "write_point", logged_write)
    spec = load_sweep(sweep_file)
    chunks = len(spec.chunks())
    assert chunks == 3 and len(spec.points) == 5
    assert run_sweep(spec, tmp_path / "out", workers=1).ok
    expected = [
        step for p in range(5) for step in [*(("run", p, c) for c in range(chunks)), ("write", p)]
    ]
    assert log == expected


def test_another_sweep_is_not_resumed_into_a_directory(sweep_file, tmp_path):
    out = tmp_path / "out"
    run_sweep(load_sweep(sweep_file), out, workers=1)
    other = make_sweep({"scenario": "paper/case-2-2", "replicates": 2}, "other.toml")
    with pytest.raises(SwarmsimError, match="holds another sweep's results"):
        run_sweep(other, out, workers=1)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(SwarmsimError, match="not a sweep's results"):
        run_sweep(other, tmp_path / "mine", workers=1)


def test_a_sweep_begun_with_another_chunk_says_which_chunk_resumes_it(tmp_path):
    """A sweep started with chunks of 512 (the fixed default before it followed the work) and
    started again without ``chunk`` is the same sweep in other chunks: refused, and told how
    to resume it."""
    table = {"scenario": "paper/case-2-2", "replicates": 3, "steps": 5}
    table["grid"] = {"control.gain": [0.5, 0.6]}
    out = tmp_path / "out"
    run_sweep(make_sweep({**table, "chunk": 512}, "s.toml"), out, workers=1)
    now = make_sweep(table, "s.toml")
    assert now.chunk != 512
    with pytest.raises(SwarmsimError, match="set chunk = 512 in the sweep file to resume it"):
        run_sweep(now, out, workers=1)
    assert run_sweep(make_sweep({**table, "chunk": 512}, "s.toml"), out, workers=1).ok
    # another sweep altogether gets no such hint
    with pytest.raises(SwarmsimError, match="name another --out") as err:
        run_sweep(make_sweep({**table, "replicates": 4}, "s.toml"), out, workers=1)
    assert "set chunk" not in str(err.value)


def test_dask_missing_says_how_to_install(monkeypatch, sweep_file, tmp_path, capsys):
    import builtins

    real_import = builtins.__import__

    def no_distributed(name, *args, **kwargs):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_distributed)
    assert main(["sweep", str(sweep_file), "--dask", "local", "--out", str(tmp_path / "o")]) == 2
    assert "pip install 'swarmsim[dask]'" in capsys.readouterr().err


# ---------------------------------------------------------------------- Python API
def test_python_api_with_any_executor(tmp_path):
    res = swarmsim.sweep(
        "paper/case-2-2",
        {"control.gain": [0.5, 0.75]},
        replicates=6,
        seed=3,
        steps=80,
        executor=InlineExecutor(),
        out=tmp_path / "api",
    )
    assert res.ok and len(res.points) == 2
    lv = res.point(1).levels()
    assert lv.shape == (6, 81, 12)
    direct = swarmsim.sweep.run_sweep(res.spec, tmp_path / "again", workers=1)
    pd.testing.assert_frame_equal(direct.points, res.points)
    fig = res.plot("fluctuation")
    assert len(fig.axes) == 1 and fig.axes[0].get_xlabel() == "control.gain"
    with pytest.raises(ValueError, match="metric = 'nope'"):
        res.plot("nope")
    assert np.isfinite(res.points["fluctuation_mean"]).all()


# ---------------------------------------------------------------------- resume after SIGKILL
RESUME = """
scenario = "paper/case-2-2"
replicates = 150
seed = 11
chunk = 50
[grid]
"control.gain" = [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9]
"""


#: The sweep command, paced: a pause after each point is in place, so that the sweep lasts
#: seconds after its first point (without it, about 1.1 s: a test process descheduled that
#: long on a loaded CI machine saw every point finish before its SIGKILL).
PACED = """
import sys, time
import swarmsim.sweep.store as store
write_point = store.SweepStore.write_point
def paced(self, *args, **kwargs):
    write_point(self, *args, **kwargs)
    time.sleep(0.3)
store.SweepStore.write_point = paced
from swarmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow  # three sweeps, one of them killed: about a minute on a loaded machine
def test_a_sweep_killed_with_sigkill_resumes_to_the_same_dataset(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    f = tmp_path / "resume.toml"
    f.write_text(RESUME)
    out = tmp_path / "killed"
    args = ["sweep", str(f), "--out", str(out), "--workers", "1", "--quiet"]
    cmd = [sys.executable, "-m", "swarmsim.cli.main", *args]
    proc = subprocess.Popen([sys.executable, "-c", PACED, *args], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out / "points" / "0" / "point.json").exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "the first point never finished"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    finished = sorted(p.name for p in (out / "points").iterdir() if (p / "point.json").exists())
    # killed part way (16 points, 0.3 s apart: even a test process descheduled for a few
    # seconds on a loaded machine kills the sweep before its end)
    assert "0" in finished and len(finished) < 16, finished
    assert not (out / "points.csv").exists()
    manifest = json.loads((out / "manifest.json").read_text())  # whole, though killed
    assert {p["state"] for p in manifest["points"]} <= {"done", "pending"}
    stamp = (out / "points" / "0" / "point.json").stat().st_mtime_ns
    # started again with the same command: finishes, without running point 0 again
    assert subprocess.run(cmd, check=False).returncode == 0
    assert (out / "points" / "0" / "point.json").stat().st_mtime_ns == stamp
    assert not list((out / "points").glob(".*"))  # no staging left behind
    run_sweep(load_sweep(f), tmp_path / "straight", workers=1)
    straight = _files(tmp_path / "straight")
    killed = _files(out)
    assert killed.keys() == straight.keys()
    differ = {k for k in killed if killed[k] != straight[k]}
    assert differ == set(), differ


def test_a_vehicle_level_point_equals_swarmsim_run(tmp_path):
    spec = make_sweep(
        {
            "scenario": "vehicles/case-2-3-aggregate",
            "model": "vehicle",
            "replicates": 3,
            "seed": 5,
            "steps": 40,
            "chunk": 2,
            "grid": {"control.gain": [0.5, 0.75]},
        },
        "vehicle-sweep.toml",
    )
    res = run_sweep(spec, tmp_path / "out", workers=1)
    assert res.ok
    point = tmp_path / "out" / "points" / "1"
    ran = tmp_path / "ran"
    args = ["run", str(point / "scenario.toml"), "--model", "vehicle", "-R", "3", "--seed", "5"]
    assert main([*args, "--steps", "40", "--out", str(ran), "--quiet"]) == 0
    for name in ("trajectories", "trips", "routes"):
        pd.testing.assert_frame_equal(
            pd.read_parquet(point / f"{name}.parquet"),
            pd.read_parquet(ran / f"{name}.parquet"),
            check_exact=True,
        )


def test_the_flat_api_name_is_the_callable_package_whichever_import_comes_first():
    import subprocess
    import sys

    code = (
        "import swarmsim{first}\n"
        "import swarmsim.sweep as pkg\n"
        "assert swarmsim.sweep is pkg and callable(pkg) and pkg.run_sweep and pkg.load_sweep\n"
        "from swarmsim.sweep import sweep\n"
        "assert sweep is pkg\n"
        "print('ok')\n"
    )
    for first in ("", "\nswarmsim.sweep", ".sweep"):
        out = subprocess.run(
            [sys.executable, "-c", code.format(first=first)], capture_output=True, text=True
        )
        assert out.stdout.strip() == "ok", out.stderr
