"""The `swarmsim` command: run, design, plot, list; outputs, errors, atomicity."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from swarmsim.cli.main import main
from swarmsim.cli.plot import levels_from_frame

SUMMARY_KEYS = {"scenario", "model", "replicates", "seed", "steps", "wall_s", "design"}
DESIGN_KEYS = {"law", "gamma_m", "delta", "delta_min", "margin", "routes", "delays"}


def test_run_writes_the_documented_files(tmp_path, capsys):
    out = tmp_path / "r"
    assert (
        main(
            ["run", "paper/case-3-3", "-R", "5", "--steps", "40", "--seed", "4", "--out", str(out)]
        )
        == 0
    )
    traj = pd.read_parquet(out / "trajectories.parquet")
    assert list(traj.columns) == ["replicate", "step", "pp", "buffer", "level"]
    assert len(traj) == 5 * 41 * 12
    assert traj["step"].min() == 0 and traj["step"].max() == 40
    assert traj["pp"].min() == 1 and traj["pp"].max() == 6
    assert set(traj["buffer"].astype(str)) == {"input", "output"}
    assert traj["level"].dtype == np.float64
    assert pd.api.types.is_integer_dtype(traj["replicate"]) and pd.api.types.is_integer_dtype(
        traj["step"]
    )
    # initial levels of the paper (Section V) at step 0 of every replicate
    first = traj[(traj.step == 0) & (traj.replicate == 2)].sort_values(["pp", "buffer"])
    np.testing.assert_array_equal(first.level.to_numpy()[0::2], [15, 40, 30, 10, 5, 2])
    np.testing.assert_array_equal(first.level.to_numpy()[1::2], [27, 25, 2, 15, 30, 17])
    s = json.loads((out / "summary.json").read_text())
    assert set(s) >= SUMMARY_KEYS and set(s["design"]) >= DESIGN_KEYS
    assert (
        s["replicates"] == 5 and s["seed"] == 4 and s["steps"] == 40 and s["model"] == "aggregate"
    )
    assert s["design"]["routes"] == [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]]
    assert all(8 <= d <= 12 for d in s["design"]["delays"])
    assert s["delay_kind"] == "route" and s["delay_range"] == [8, 12]
    assert s["design"]["delta_min"] == pytest.approx(2.1832, abs=1e-4)
    assert (out / "scenario.toml").read_text().startswith("#")
    routes = pd.read_parquet(out / "routes.parquet")
    assert set(routes.columns) == {"replicate", "step", "route", "u_c", "u_a"}
    assert "results in" in capsys.readouterr().out
    # ordinary permissions (the temporary files and folders they were staged in are 0600/0700)
    assert (out.stat().st_mode & 0o777) == 0o777 & ~_umask()
    assert ((out / "summary.json").stat().st_mode & 0o777) == 0o666 & ~_umask()


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_run_is_reproducible(tmp_path):
    for k in (1, 2):
        assert (
            main(
                [
                    "run",
                    "paper/case-2-1",
                    "-R",
                    "3",
                    "--steps",
                    "30",
                    "-q",
                    "--out",
                    str(tmp_path / str(k)),
                ]
            )
            == 0
        )
    a = pd.read_parquet(tmp_path / "1" / "trajectories.parquet")
    b = pd.read_parquet(tmp_path / "2" / "trajectories.parquet")
    pd.testing.assert_frame_equal(a, b)


def test_plot_round_trip_and_png(tmp_path):
    out = tmp_path / "r"
    main(["run", "paper/case-1", "-R", "4", "--steps", "20", "-q", "--out", str(out)])
    traj = pd.read_parquet(out / "trajectories.parquet")
    levels = levels_from_frame(traj)
    assert levels.shape == (4, 21, 12)
    assert not np.isnan(levels).any()
    row = traj[
        (traj.replicate == 3) & (traj.step == 7) & (traj.pp == 4) & (traj.buffer == "output")
    ]
    assert levels[3, 7, 7] == row.level.item()
    assert main(["plot", str(out), "--out", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_design_json_and_text(capsys):
    assert main(["design", "paper/case-2-3", "--json"]) == 0
    block = json.loads(capsys.readouterr().out)
    assert block["design"]["delta_min"] == pytest.approx(2.1024, abs=1e-4)
    assert block["design"]["gamma_m"] == pytest.approx([1.0512] * 6, abs=1e-4)
    assert all(c["holds"] for c in block["certificates"])
    assert main(["design", "examples/star-fork-join"]) == 0
    text = capsys.readouterr().out
    assert "cyclic formula" in text and "margin" in text


def test_list_names_the_paper_cases(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for c in ("case-1", "case-2-1", "case-2-2", "case-2-3", "case-3-1", "case-3-2", "case-3-3"):
        assert f"paper/{c}" in out


def test_bad_scenario_exits_2_with_file_key_value(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nsteps = 10\n[factory]\ntopology = "cycel"\nsize = 3\nproduction_gain = 0.1\n'
                   '[control]\nlaw = "procedure1"\ngain = 0.3\n')  # fmt: skip
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "factory.topology" in err and "cycel" in err
    assert not (tmp_path / "o").exists()


def test_usage_errors_exit_2(tmp_path, capsys):
    assert main(["run", "paper/case-1", "-R", "0", "--out", str(tmp_path / "o")]) == 2
    assert "--replicates" in capsys.readouterr().err
    assert main(["run", "no/such-scenario"]) == 2
    rrd = ["--rerun", str(tmp_path / "x.rrd")]
    for bad in ("0", "101"):  # both sides of 1..100
        assert main(["run", "paper/case-1", *rrd, "--samples-per-step", bad]) == 2
        err = capsys.readouterr().err
        assert f"swarmsim run: --samples-per-step = {bad}: an integer in 1..100" in err
    ok = ["run", "paper/case-1", "--out", str(tmp_path / "o"), *rrd, "--steps", "2"]
    assert main([*ok, "--samples-per-step", "100"]) == 0
    capsys.readouterr()
    assert main(["rerun", str(tmp_path / "o"), "--samples-per-step", "101"]) == 2
    assert "swarmsim rerun: --samples-per-step = 101" in capsys.readouterr().err
    (tmp_path / "x.rrd").unlink()
    shutil.rmtree(tmp_path / "o")
    assert main(["run", "paper/case-1", "-R", "2", *rrd, "--replicate", "2"]) == 2
    assert "--replicate = 2: must be in 0..1" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.rrd").exists()


def _listing(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


@pytest.mark.parametrize("exc", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_failed_run_keeps_earlier_results(tmp_path, monkeypatch, exc):
    out = tmp_path / "r"
    assert main(["run", "paper/case-1", "-R", "2", "--steps", "10", "-q", "--out", str(out)]) == 0
    before = _listing(out)
    import swarmsim.cli.run as run_mod

    calls = {"n": 0}
    real = run_mod.write_parquet

    def failing(frame, target):
        calls["n"] += 1
        if calls["n"] == 2:  # the second table: one file of the new run is already written
            raise exc
        return real(frame, target)

    monkeypatch.setattr(run_mod, "write_parquet", failing)
    code = None
    try:
        code = main(["run", "paper/case-2-2", "-R", "3", "--steps", "12", "-q", "--out", str(out)])
    except RuntimeError:
        code = "raised"
    assert code in ("raised", 130)
    assert _listing(out) == before  # the earlier results, byte for byte
    assert [p.name for p in tmp_path.iterdir()] == ["r"]  # no staging directory left behind


def test_rerun_of_an_existing_directory_replaces_its_results_and_keeps_other_files(tmp_path):
    out = tmp_path / "r"
    main(["run", "paper/case-1", "-R", "2", "--steps", "10", "-q", "--out", str(out)])
    (out / "notes.txt").write_text("the user's")  # not swarmsim's: never deleted
    main(["run", "paper/case-1", "-R", "3", "--steps", "10", "-q", "--out", str(out)])
    assert (out / "notes.txt").read_text() == "the user's"
    assert json.loads((out / "summary.json").read_text())["replicates"] == 3


def test_run_refuses_to_replace_a_directory_of_other_files(tmp_path, monkeypatch, capsys):
    """--out is replaced whole, so a folder that is not swarmsim results is left alone."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("precious")
    args = ["run", "paper/case-1", "-R", "2", "--steps", "5", "-q"]
    assert main([*args, "--out", str(mine)]) == 2
    assert "--out" in capsys.readouterr().err
    assert _listing(mine) == {"notes.txt": b"precious"}
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main([*args, "--out", str(empty)]) == 0  # an empty folder is fine
    monkeypatch.chdir(mine)
    for out in (".", ".."):  # the working directory and above it: never
        assert main([*args, "--out", out]) == 2
    assert sorted(_listing(mine)) == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "mine"]


def test_negative_seed_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "paper/case-1", "--seed", "-1", "--out", str(out)]) == 2
    assert "--seed" in capsys.readouterr().err and not out.exists()


def test_plot_of_a_broken_trajectories_file_is_an_error(tmp_path, capsys):
    (tmp_path / "trajectories.parquet").write_bytes(b"junk")
    assert main(["plot", str(tmp_path)]) == 2
    assert "trajectories.parquet" in capsys.readouterr().err
    pd.DataFrame({"a": [1]}).to_parquet(tmp_path / "trajectories.parquet")
    assert main(["plot", str(tmp_path)]) == 2
    assert not (tmp_path / "levels.png").exists()


def test_design_says_when_the_plant_is_not_the_designed_model(capsys):
    assert main(["design", "paper/case-2-2"]) == 0  # Procedure 1 on a plant with delay 5
    text = capsys.readouterr().out
    assert "note:" in text and "designed for delay 0, plant 5" in text
    assert main(["design", "paper/case-2-3"]) == 0  # d_n = d = 5: the certified model
    assert "note:" not in capsys.readouterr().out


def test_design_into_a_closed_pipe_is_no_traceback(monkeypatch):
    """`swarmsim design X | head`: the reader has gone; exit quietly, not with a traceback."""
    import io

    class ClosedPipe(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("sys.stdout", ClosedPipe())
    assert main(["design", "paper/case-1"]) == 0


def test_a_run_too_large_for_memory_is_refused_up_front(tmp_path, capsys):
    out = tmp_path / "o"
    # 1e8 replicates of the 12-buffer paper factory: 2.7 TiB of levels
    assert main(["run", "paper/case-1", "-R", "100000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--replicates = 100000000" in err and "GiB" in err and not out.exists()


def test_vehicles_table_is_validated_even_for_an_aggregate_run(tmp_path, capsys):
    bad = tmp_path / "typo.toml"
    bad.write_text('name = "x"\nsteps = 5\n[factory]\ntopology = "cycle"\nsize = 3\nproduction_gain = 0.1\n'
                   '[control]\nlaw = "procedure1"\ngain = 0.3\n[vehicles]\nfleeet = 3\n')  # fmt: skip
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "typo.toml" in err and "vehicles.fleeet" in err
    assert main(["design", str(bad)]) == 2


@pytest.mark.parametrize("command", [["paper", "-R", "50"], ["compare", "paper/case-2-3"]])
def test_long_commands_refuse_a_foreign_out_directory_before_computing(tmp_path, capsys, command):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not a swarmsim result")
    assert main([*command, "--out", str(foreign)]) == 2
    assert "not swarmsim results" in capsys.readouterr().err
    assert (foreign / "notes.txt").read_text() == "not a swarmsim result"


def test_progress_bar_only_on_a_terminal_and_no_thread_without_one(monkeypatch):
    """On a TTY the bar counts replicate-steps on stderr; with --quiet or without a TTY
    there is no tqdm at all (a disabled one still starts tqdm's monitor thread, which keeps
    a later `run --rerun` in the same process from forking its recorder)."""
    import io
    import threading

    from swarmsim.cli.common import progress_bar

    before = threading.active_count()
    with progress_bar(10, "quiet", quiet=True) as update:
        update(5)
    assert threading.active_count() == before

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    err = Tty()
    monkeypatch.setattr("sys.stderr", err)
    with progress_bar(10, "shown", quiet=False) as update:
        update(4)
        update(6)
    assert "shown" in err.getvalue() and "rep-step" in err.getvalue()  # a bar was drawn
