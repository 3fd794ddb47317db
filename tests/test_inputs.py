"""Bad inputs get one line naming the file/key/value or option and what is allowed, exit 2, no
traceback, before the work (issue 9, section 4). Each case here ended otherwise before."""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from swarmsim.cli.main import main
from swarmsim.scenario.builtin import builtin_root
from swarmsim.scenario.limits import MAX_DELAY, MAX_NOMINAL_DELAY

CASE = builtin_root() / "paper" / "case-2-3.toml"


def edited(tmp_path: Path, old: str, new: str, name: str = "s.toml") -> Path:
    """case-2-3.toml with the line starting ``old`` replaced by ``new``."""
    text = CASE.read_text()
    lines = [new if line.startswith(old) else line for line in text.splitlines()]
    assert lines != text.splitlines(), f"no line starts with {old!r}"
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def one_line_error(capsys, code: int, *words: str) -> str:
    """Assert exit 2 and a single 'swarmsim: error:' line holding ``words``; return it."""
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("swarmsim: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# ---------------------------------------------------------------------- limits of the scenario
@pytest.mark.parametrize("value", [1000, 1_000_000])
def test_nominal_delay_beyond_the_limit_is_refused_at_once(tmp_path, capsys, value):
    path = edited(tmp_path, "nominal_delay", f"nominal_delay = {value}")
    t0 = time.perf_counter()
    code = main(["design", str(path)])
    assert time.perf_counter() - t0 < 10  # it took minutes (1000) or 22.8 GB (10^6)
    one_line_error(
        capsys, code, str(path), "control.nominal_delay", str(value), f"at most {MAX_NOMINAL_DELAY}"
    )


def test_nominal_delay_at_the_limit_is_accepted(tmp_path, capsys):
    path = edited(tmp_path, "nominal_delay", f"nominal_delay = {MAX_NOMINAL_DELAY}")
    assert main(["design", str(path), "--json"]) == 0
    block = json.loads(capsys.readouterr().out)["design"]
    assert block["nominal_delay"] == [MAX_NOMINAL_DELAY] * 6


def test_procedure2_takes_long_transport_delays_as_nominal_ones_and_refuses_them(tmp_path, capsys):
    path = edited(tmp_path, "delay = 5", f"delay = {MAX_NOMINAL_DELAY + 1}")
    path.write_text(path.read_text().replace("nominal_delay = 5", ""))
    code = main(["run", str(path), "--out", str(tmp_path / "o"), "-q"])
    one_line_error(
        capsys, code, "transport.delay", str(MAX_NOMINAL_DELAY + 1), "control.nominal_delay"
    )
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "line",
    ["delay = 1000000000", "delay = [5, 5, 5, 5, 5, 1000000000]",
     'delay = {min = 1, max = 1000000000, per = "route"}'],
)  # fmt: skip
def test_transport_delays_beyond_the_limit_are_refused(tmp_path, capsys, line):
    path = edited(tmp_path, "delay = 5", line)
    path.write_text(path.read_text().replace('law = "procedure2"', 'law = "procedure1"')
                    .replace("nominal_delay = 5", ""))  # fmt: skip
    code = main(["run", str(path), "--out", str(tmp_path / "o"), "-q"])  # was a MemoryError
    one_line_error(capsys, code, "transport.delay", "1000000000", f"at most {MAX_DELAY:,}")


def test_position_interval_too_small_is_refused(tmp_path, capsys):
    path = tmp_path / "v.toml"
    path.write_text(CASE.read_text() + "\n[vehicles]\nposition_interval = 1e-9\n")
    code = main(["run", str(path), "--model", "vehicle", "--out", str(tmp_path / "o"), "-q"])
    one_line_error(capsys, code, "vehicles.position_interval", "1e-09", ">= 0.01")


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("input_levels", "input_levels = [1e300, 40, 30, 10, 5, 2]", "factory.input_levels[1]"),
        ("rate = 0.05", "rate = 1e300", "flows[1].rate"),
        ("amount", "amount = -1.5e308", "disturbances[1].amount"),
    ],
)
def test_material_that_would_overflow_is_refused(tmp_path, capsys, old, new, key):
    path = edited(tmp_path, old, new)  # today: exit 0 and a NaN (or 1e286) mass balance
    code = main(["run", str(path), "--out", str(tmp_path / "o"), "-q"])
    one_line_error(capsys, code, key, "[-1e+12, 1e+12]")
    assert not (tmp_path / "o").exists()


def test_material_beyond_float64_resolution_over_the_run_is_refused_before_it(tmp_path, capsys):
    # every value is within its limit, but the flows add 1e12 a step for 10^4 steps
    path = edited(tmp_path, "rate = 0.05", "rate = 1e12")
    t0 = time.perf_counter()
    code = main(["run", str(path), "--steps", "10000", "--out", str(tmp_path / "o"), "-q"])
    assert time.perf_counter() - t0 < 10
    one_line_error(capsys, code, "10000 steps", "2^53")


def test_a_run_whose_state_overflowed_or_lost_mass_is_not_written(tmp_path, capsys, monkeypatch):
    """The check after the run (for what no limit foresees): levels with inf/NaN, or a mass
    balance broken beyond rounding (1e286 units passed without a word)."""
    import swarmsim.cli.run as run_mod

    real = run_mod.simulate

    def corrupt(how):
        def simulate(args, scenario, update):
            result = real(args, scenario, update)
            if how == "nan":
                result.levels[0, 5, 3] = np.inf
            elif how == "huge":
                result.in_transit[0, 7] += 1e286
            else:  # one unit lost: far above rounding at ~200 units in play
                result.in_transit[0, 7] += 1.0
            return result

        return simulate

    out = tmp_path / "o"
    cases = (
        ("nan", ("inf/NaN", "step 5")),
        ("huge", ("1e+286 units",)),
        ("unit", ("mass balance is off by 1 units",)),
    )
    for how, words in cases:
        monkeypatch.setattr(run_mod, "simulate", corrupt(how))
        code = main(["run", "paper/case-1", "--steps", "200", "--out", str(out), "-q"])
        one_line_error(capsys, code, *words, "no results were written")
        assert not out.exists()
    monkeypatch.setattr(run_mod, "simulate", real)
    assert main(["run", "paper/case-1", "--steps", "200", "--out", str(out), "-q"]) == 0


def test_balance_check_accepts_rounding_and_flags_the_rest():
    from swarmsim.balance import BALANCE_RTOL, balance_problem

    levels = np.full((2, 4, 6), 1e6)
    transit = np.zeros((2, 4))
    scale = 6e6
    assert balance_problem(levels, transit, np.full((2, 4), 0.5 * BALANCE_RTOL * scale)) is None
    assert "mass balance" in balance_problem(
        levels, transit, np.full((2, 4), 2 * BALANCE_RTOL * scale)
    )
    assert "mass balance" in balance_problem(levels, transit, np.full((2, 4), np.nan))
    levels[1, 2, 0] = np.nan
    assert "replicate 1, step 2" in balance_problem(levels, transit, np.zeros((2, 4)))


# ---------------------------------------------------------------------- the scenario argument
def test_a_directory_given_as_the_scenario_is_named_as_such(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scen").mkdir()
    line = one_line_error(capsys, main(["design", "scen"]), "scen", "is a directory")
    assert "no such file" not in line


def test_a_fifo_given_as_the_scenario_is_named_as_such_and_not_read(tmp_path, capsys):
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)  # reading it would block: nobody writes
    line = one_line_error(capsys, main(["design", str(fifo)]), str(fifo), "FIFO")
    assert "no such file" not in line


def test_an_oversized_scenario_file_is_refused_unread(tmp_path, capsys):
    from swarmsim.scenario.limits import MAX_SCENARIO_BYTES

    path = tmp_path / "huge.toml"
    with path.open("wb") as fh:
        fh.write(CASE.read_bytes() + b"\n#")
        fh.seek(MAX_SCENARIO_BYTES + 10)
        fh.write(b"\n")
    one_line_error(capsys, main(["design", str(path)]), str(path), f"{MAX_SCENARIO_BYTES:,} bytes")


def test_a_long_bad_value_is_shown_shortened(tmp_path, capsys):
    path = edited(tmp_path, "gain", f"gain = [{', '.join(['0.5'] * 100_000)}]")
    line = one_line_error(capsys, main(["design", str(path)]), "control.gain", "one per route")
    assert len(line) < 600 and "characters)" in line


# ---------------------------------------------------------------------- options of `run`
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["-R", "2", "--detail", "5"], ("--detail 5", "0..1")),
        (["--detail", "-1"], ("--detail -1", "0..0")),
        (["--model", "vehicle", "--workers", "0"], ("--workers 0", "1..")),
        (["--model", "vehicle", "--workers", "-2"], ("--workers -2", "1..")),
        (["--model", "vehicle", "--workers", "100"], ("--workers 100", "1..")),
        (["--workers", "2"], ("--workers 2", "--model vehicle")),
        (["--model", "vehicle", "--fleet", "3"], ("--fleet 3", "physical")),
        (["--model", "vehicle", "--mode", "aggregate", "--fleet", "3"], ("--fleet 3", "physical")),
    ],
)
def test_run_options_that_were_accepted_without_a_word(tmp_path, capsys, argv, words):
    out = tmp_path / "o"
    code = main(["run", "paper/case-2-3", "--steps", "160", "-q", "--out", str(out), *argv])
    one_line_error(capsys, code, *words)
    assert not out.exists()


def test_fleet_with_the_physical_mode_is_still_taken(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["run", "paper/case-2-3", "--model", "vehicle", "--mode", "physical", "--fleet", "7"]
    assert main([*argv, "--steps", "160", "-q", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["fleet"] == 7


def test_steps_shorter_than_a_disturbance_is_said_and_recorded(tmp_path, capsys):
    """Not refused (every shipped scenario has a disturbance at step 100-200 and short looks
    at them are common), but no longer silent: a note on stderr (unless --quiet) and in
    summary.json."""
    out = tmp_path / "o"
    assert main(["run", "paper/case-2-3", "--steps", "100", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert re.search(
        r"note: --steps 100 ends before disturbances\[1\]\.step = 150 .*--steps >= 150", err
    )
    assert json.loads((out / "summary.json").read_text())["disturbances_not_applied"] == [1]
    assert main(["run", "paper/case-2-3", "--steps", "100", "-q", "--out", str(out)]) == 0
    assert capsys.readouterr().err == ""  # --quiet: in summary.json only
    assert json.loads((out / "summary.json").read_text())["disturbances_not_applied"] == [1]
    assert main(["run", "paper/case-2-3", "--steps", "150", "-q", "--out", str(out)]) == 0
    assert "note" not in capsys.readouterr().err
    assert "disturbances_not_applied" not in json.loads((out / "summary.json").read_text())


# ---------------------------------------------------------------------- plot
@pytest.mark.parametrize(
    ("content", "words"),
    [
        (b'{"scenario": "case-2-3", "mod', ("UTF-8 JSON",)),
        (b"[1, 2, 3]", ("found a list",)),
        (b"\xff\xfe\x00\x01binary", ("UTF-8",)),
        (b'{"design": ["procedure2"]}', ("'design' object", "found a list")),
    ],
)
def test_plot_on_a_broken_summary_is_one_line(tmp_path, capsys, content, words):
    res = tmp_path / "res"
    assert main(["run", "paper/case-1", "--steps", "150", "-q", "--out", str(res)]) == 0
    (res / "summary.json").write_bytes(content)
    code = main(["plot", str(res), "--out", str(tmp_path / "f.png")])
    one_line_error(capsys, code, str(res / "summary.json"), *words)
    assert not (tmp_path / "f.png").exists()


# ---------------------------------------------------------------------- memory
_MEASURE = """
import json, resource, sys
import swarmsim.memory as memory_mod
from swarmsim.cli.main import main
from swarmsim.memory import peak_resident_bytes

seen = {}
real = memory_mod.run_memory


def spy(*args, **kwargs):
    parts = real(*args, **kwargs)
    seen.update(parts)
    return parts


memory_mod.run_memory = spy  # swarmsim run imports it from there when it checks
code = main(sys.argv[1:])
peak = peak_resident_bytes()  # not ru_maxrss: that starts from the parent's (the test worker's)
maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"code": code, "peak": peak, "ru_maxrss": maxrss, **seen}))
"""


def measure_run(tmp_path: Path, *argv: str) -> dict:
    """Run ``swarmsim run ARGV`` in a fresh process; its peak resident size (VmHWM: its own,
    whatever the test worker that starts it holds) and the parts of the memory guard's
    estimate."""
    import subprocess
    import sys

    # Warm numba's on-disk caches first with the same run: the estimate counts the compiled
    # code as cached (COMPILE_BYTES), and a cold compile of any function this run's path uses
    # (the first run after an install) takes several hundred MB more; in a fresh clone that
    # made the first measurement fail and every later one pass.
    warm = subprocess.run(
        [sys.executable, "-m", "swarmsim", "run", *argv, "-q", "--out", str(tmp_path / "warm")],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert warm.returncode == 0, warm.stderr[-2000:]
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-c", _MEASURE, "run", *argv, "-q", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    data = json.loads(proc.stdout.splitlines()[-1])
    assert data["code"] == 0
    return data


def _check_memory_figures(data: dict, three_x: bool = True) -> None:
    levels, peak, estimate = data["levels"], data["peak"], data["total"]
    # the guard's estimate is within 1.5x of the peak measured
    assert peak / 1.5 <= estimate <= 1.5 * peak, (estimate / 2**20, peak / 2**20)
    if three_x:  # the run's peak stays within 3x its levels
        assert peak <= 3 * levels, (peak / 2**20, levels / 2**20)


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="VmHWM is Linux's")
def test_a_childs_peak_is_its_own_not_its_parents():
    # Inside the full suite a test worker holds 700-1,000 MB; a run it started reported that
    # as its own ru_maxrss (260-520 MB above the same run started from a small process).
    import subprocess
    import sys

    child = (
        "import resource; from swarmsim.memory import peak_resident_bytes; "
        "print(peak_resident_bytes(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)"
    )
    held = np.ones(600 * 2**20 // 8)  # this process: 600 MB more, touched
    out = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True)
    del held
    peak, maxrss = (int(v) for v in out.stdout.split())
    assert maxrss > 600 * 2**20  # what the earlier measurement read: the parent's peak
    assert peak < 200 * 2**20  # the child's own (an interpreter and swarmsim's imports)


def test_memory_of_a_long_single_replicate_is_estimated_within_1_5x(tmp_path):
    """-R 1 with many steps: the tidy tables are written in batches of steps (a single
    replicate was one frame, 7.8 GB for 0.96 GB of levels at 10^7 steps). The guard's
    estimate is a correctness property of the guard (a run it lets through must fit), so
    this runs in the default suite; it measures a fresh process, whatever this one holds."""
    data = measure_run(tmp_path, "paper/case-2-3", "-R", "1", "--steps", "600000")
    # the 3x bound is held by the bench tests below: at 55 MB of levels the fixed costs
    # (about 330 MB: the interpreter, numpy, pandas, pyarrow, numba) would decide it
    _check_memory_figures(data, three_x=False)


@pytest.mark.bench  # memory targets are benchmarks, run with -m bench
@pytest.mark.parametrize(
    "argv",
    [["-R", "1", "--steps", "10000000"], ["-R", "1000000", "--steps", "20", "--detail"]],
    ids=["R1-T1e7", "R1e6-T20"],
)
def test_memory_of_the_issues_runs_is_within_3x_of_the_levels(tmp_path, argv):
    """The two runs of issue 9 (7.8 GB for 0.96 GB of levels, 4.5 GB for 2 GB)."""
    data = measure_run(tmp_path, "paper/case-2-3", *argv)
    _check_memory_figures(data)
