"""The command starts fast: ``swarmsim --help`` and ``swarmsim list`` import no heavy library
(the < 0.5 s target itself is measured by ``swarmsim bench --suite startup``, never here)."""

from __future__ import annotations

import re
import subprocess

import pytest

from swarmsim.bench import startup
from swarmsim.cli.main import COMMANDS, main


def _imports(argv: list[str]) -> tuple[subprocess.CompletedProcess, set[str]]:
    done = subprocess.run(startup.command_start(argv), capture_output=True, text=True, timeout=120)
    last = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
    return done, {m for m in last.split(",") if m}


@pytest.mark.parametrize("argv", [["--help"], ["list"], ["--version"], ["list", "-q"]])
def test_help_and_list_import_no_heavy_library(argv):
    done, heavy = _imports(argv)
    assert done.returncode == 0, done.stderr
    assert heavy == set(), f"swarmsim {' '.join(argv)} imported {sorted(heavy)}"


def test_the_probe_sees_a_heavy_import():
    """The check above can fail: a command that loads the scenario imports NumPy and SciPy."""
    done, heavy = _imports(["design", "paper/case-1"])
    assert done.returncode == 0, done.stderr
    assert {"numpy", "scipy"} <= heavy


def test_help_lists_every_command_in_the_documented_order(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    # a command's line starts with 4 spaces and its name; wrapped help lines with more
    listed = [line.split()[0] for line in out.splitlines() if re.match(r"    \S", line)]
    assert listed == [name for name, _ in COMMANDS]
    flat = " ".join(out.split())  # argparse wraps the help lines
    for name, text in COMMANDS:
        assert f"{name} {text}" in flat


def test_list_names_every_builtin_scenario_with_its_description(capsys):
    from swarmsim.scenario import builtin_names, load_scenario, resolve_scenario

    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == builtin_names()
    for line, name in zip(lines, builtin_names(), strict=True):
        assert line.endswith(load_scenario(resolve_scenario(name)).description)


def test_startup_bench_reports_both_commands_against_the_interpreter():
    rows = startup.run_benchmarks(quick=True)
    names = [r["name"] for r in rows]
    assert names == [
        "python -c pass (the interpreter's start)",
        "every command module imported (reference)",
        "swarmsim --help start",
        "swarmsim list start",
        "swarmsim run (case 2-2, R=100) exit",
    ]
    for row in rows[2:4]:
        assert row["target"] == "< 0.5 s" and row["ok"] is None  # quick: not judged
        assert row["value"] > rows[0]["value"] * 0.5  # it starts the interpreter too
        assert "heavy imports: none" in row["note"]
    exit_row = rows[4]
    assert exit_row["target"] is None and exit_row["ok"] is None
    assert 0 < exit_row["value"] < 60
    assert "without the freeze" in exit_row["note"]


@pytest.mark.bench
def test_help_and_list_start_within_the_target():
    rows = {r["name"]: r for r in startup.run_benchmarks(quick=False)}
    for name in ("swarmsim --help start", "swarmsim list start"):
        assert rows[name]["ok"], rows[name]


@pytest.mark.parametrize("name", [name for name, _ in COMMANDS])
def test_command_help_has_no_restructuredtext_markup(name, capsys):
    with pytest.raises(SystemExit) as info:
        main([name, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: swarmsim {name}")
    for markup in ("``", ":mod:", ":func:", ":class:", ":data:", "`"):
        assert markup not in out, f"swarmsim {name} --help shows {markup!r}"
    assert "--quiet" in out  # every command takes it


def test_plain_text_removes_roles_literals_and_interpreted_text():
    from swarmsim.cli.main import plain_text

    text = "see :mod:`swarmsim.analysis.checks`, :func:`~swarmsim.api.simulate`, ``-R 5`` and `swarmsim list`"
    assert plain_text(text) == "see swarmsim.analysis.checks, simulate, -R 5 and swarmsim list"
    assert plain_text("no markup: 5 < 6") == "no markup: 5 < 6"
