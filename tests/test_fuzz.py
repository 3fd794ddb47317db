"""Fuzzing the command line with hostile scenario files and options (issue 9, section 5).

Hypothesis takes one of a few valid scenarios and breaks some of its keys: wrong types
(strings, booleans, dates, tables), NaN and infinities, huge and negative numbers, empty values,
lists of the wrong length, unknown keys, missing keys. Every command must then end with exit
0, 1 (``check`` only) or 2, print no traceback, change nothing outside ``--out``, and finish
in bounded time. Most cases run in-process (``swarmsim.cli.main.main``) for speed, under an
address-space limit; a few run the real command in a subprocess with a memory limit and a
timeout.

The default budget keeps the file near half a minute; ``-m slow`` runs many more cases.
"""

from __future__ import annotations

import contextlib
import copy
import datetime
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scenario_tables import procedure2_cycle

from swarmsim.cli.main import main

#: Seconds one in-process command may take (generous: the machine is shared and loaded).
CASE_SECONDS = 30
#: Address space a fuzzed command may add to the test process, bytes.
EXTRA_ADDRESS_SPACE = 6 * 2**30
#: Cases in the default suite, and in the slow one, per test.
DEFAULT, SLOW = 40, 400

# ---------------------------------------------------------------------- valid starting points
BASES: list[dict[str, Any]] = [
    # the paper's kind: a cycle under Procedure 2 with flows and a disturbance
    procedure2_cycle(
        "fuzz-cycle",
        "a cycle",
        20,
        [5, 6, 7, 8],
        [3.0, 2.0, 1.0, 0.5],
        delay=2,
        disturbance=(10, 2, -3.0),
    ),
    {  # an explicit graph with a layout, per-route lists and a vehicle floor
        "name": "fuzz-graph",
        "steps": 15,
        "factory": {
            "topology": "graph",
            "routes": [[1, 2], [2, 3], [3, 1], [1, 3]],
            "positions": [[0, 0], [10, 0], [5, 8]],
            "production_gain": [0.1, 0.2, 0.3],
            "input_levels": 4.0,
        },
        "control": {
            "law": "procedure1",
            "normalizer": "linear",
            "theta_max": 5.0,
            "gain": [0.5, 0.6, 0.7, 0.8],
            "delta": [2.0, 2.0, 2.5, 3.0],
        },
        "transport": {"delay": [1, 2, 3, 1]},
        "vehicles": {
            "mode": "physical",
            "fleet": 6,
            "speed": 5.0,
            "capacity": {"input": 50, "output": [40, 40, 40]},
            "breakdowns": {"mtbf": 100, "mttr": 5},
            "position_interval": 0.5,
        },
    },
    {  # delays drawn per trip, tanh, consensus-free Procedure 2 with a nominal delay list
        "name": "fuzz-trip",
        "steps": 12,
        "seed": 7,
        "factory": {"topology": "star", "size": 4, "production_gain": 0.2},
        "control": {
            "law": "procedure2",
            "normalizer": "tanh",
            "gain": 1.5,
            "nominal_delay": [2, 2, 2, 2],
        },
        "transport": {"delay": {"min": 1, "max": 2, "per": "trip"}},
        "vehicles": {"transit": {"model": "trip", "min": 1, "max": 3}},
    },
]

# ---------------------------------------------------------------------- hostile values
#: Huge values are ones a check must refuse (10^9 steps or replicates fail the memory guard);
#: legal but long values (10^6 vehicle-level steps ran 195 s) are no input error, so none.
HUGE_INTS = [2**63 - 1, -(2**63), 10**9, 10**15, -1, 0]
ODD_FLOATS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 1e-9, 0.5, 2.5]

scalars = st.one_of(
    st.booleans(),
    st.sampled_from(HUGE_INTS),
    st.integers(-5, 50),
    st.sampled_from(ODD_FLOATS),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["", "min", "auto", "input", "graph", "trip", "physical", "route"]),
    st.just(datetime.date(2020, 1, 1)),
    st.just(datetime.time(12, 30)),
)
hostile = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6),
        st.dictionaries(
            st.sampled_from(["min", "max", "per", "x", "model", "input"]), inner, max_size=3
        ),
    ),
    max_leaves=8,
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a scenario table: tables, leaves and list items."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _set(table: Any, path: tuple, value: Any) -> None:
    *head, last = path
    for k in head:
        table = table[k]
    if value is _DELETE:
        del table[last]
    else:
        table[last] = value


_DELETE = object()


@st.composite
def scenarios(draw) -> dict[str, Any]:
    """A base scenario with one to three keys broken (replaced, resized, deleted or added)."""
    table = copy.deepcopy(draw(st.sampled_from(BASES)))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(table)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        action = draw(st.sampled_from(["replace", "replace", "resize", "delete", "unknown"]))
        target = table
        with contextlib.suppress(KeyError, IndexError, TypeError):
            for k in path:
                target = target[k]
        if action == "replace":
            _set(table, path, draw(hostile))
        elif action == "resize" and isinstance(target, list):
            n = draw(st.sampled_from([0, 1, 2, 50]))
            _set(table, path, (target * 50)[:n] if target else [draw(scalars)] * n)
        elif action == "delete":
            _set(table, path, _DELETE)
        elif isinstance(target, dict):
            target[draw(st.sampled_from(["extra", "Steps", "delay ", ""]))] = draw(scalars)
        else:
            _set(table, path, draw(hostile))
    return table


# ---------------------------------------------------------------------- the harness
def _tree(root: Path, skip: Path) -> dict[str, tuple]:
    """Every path below ``root`` (except below ``skip``) with its size and mtime."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        if d == skip or skip in d.parents:
            dirnames[:] = []
            continue
        for name in filenames + dirnames:
            p = d / name
            if p == skip:
                continue
            with contextlib.suppress(OSError):
                s = p.lstat()
                out[str(p.relative_to(root))] = (s.st_size, s.st_mtime_ns)
    return out


@contextlib.contextmanager
def address_space_limit(extra: int):
    """RLIMIT_AS of this process at its current size plus ``extra`` bytes, restored after."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/statm") as fh:
        size = int(fh.read().split()[0]) * resource.getpagesize()
    limit = size + extra if hard == resource.RLIM_INFINITY else min(hard, size + extra)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def run_cli(workdir: Path, argv: list[str], allowed: tuple[int, ...], capsys) -> int:
    """``main(argv)`` in ``workdir``: an allowed exit code, no traceback, one error line on
    exit 2, nothing changed outside ``workdir/out``, within CASE_SECONDS."""
    out = workdir / "out"
    before = _tree(workdir, out)
    cwd = os.getcwd()
    os.chdir(workdir)
    t0 = time.perf_counter()
    try:
        with address_space_limit(EXTRA_ADDRESS_SPACE):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse: a usage error is exit 2
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(cwd)
    elapsed = time.perf_counter() - t0
    captured = capsys.readouterr()
    named = _named_outputs(argv)  # --rerun FILE is an output the user asked for
    assert code in allowed, (argv, code, captured.err[-2000:])
    assert "Traceback" not in captured.err, captured.err[-2000:]
    if code == 2:
        errors = [ln for ln in captured.err.splitlines() if ln.startswith("swarmsim: error:")]
        assert len(errors) == 1 or "usage:" in captured.err, captured.err[-2000:]
    after = {k: v for k, v in _tree(workdir, out).items() if k not in named}
    assert after == before, "a file outside --out changed"
    assert elapsed < CASE_SECONDS, (argv, elapsed)
    return code


def _named_outputs(argv: list[str]) -> set[str]:
    """The files other than --out that the command line names as outputs (relative)."""
    return {argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--rerun"}


def _write(workdir: Path, table: dict) -> Path:
    path = workdir / "scenario.toml"
    path.write_text(tomli_w.dumps(table))
    return path


def _fresh(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


COUNTS: dict[str, int] = {}


def _count(name: str, code: int) -> None:
    COUNTS[f"{name}:{code}"] = COUNTS.get(f"{name}:{code}", 0) + 1


# ---------------------------------------------------------------------- scenario files
def _scenario_case(tmp_path_factory, capsys, table: dict, command: str) -> None:
    workdir = _fresh(tmp_path_factory)
    path = _write(workdir, table)
    if command == "design":
        argv, allowed = ["design", str(path)], (0, 2)
    elif command == "check":
        argv = ["check", str(path), "--no-montecarlo", "--random-states", "20"]
        allowed = (0, 1, 2)
    else:
        model = ["--model", "vehicle"] if command == "vehicle" else []
        argv, allowed = ["run", str(path), "-q", "--out", str(workdir / "out"), *model], (0, 2)
    code = run_cli(workdir, argv, allowed, capsys)
    _count(command, code)
    if command in ("run", "vehicle") and code == 0:
        assert (workdir / "out" / "summary.json").is_file()


_cases = given(table=scenarios(), command=st.sampled_from(["design", "run", "vehicle", "check"]))
_common = {
    "deadline": None,
    "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    "derandomize": True,
}


@settings(max_examples=DEFAULT, **_common)
@_cases
def test_hostile_scenario_files(tmp_path_factory, capsys, table, command):
    _scenario_case(tmp_path_factory, capsys, table, command)


@pytest.mark.slow
@settings(max_examples=SLOW, **{**_common, "derandomize": False})
@_cases
def test_hostile_scenario_files_large_budget(tmp_path_factory, capsys, table, command):
    _scenario_case(tmp_path_factory, capsys, table, command)


# ---------------------------------------------------------------------- command lines
INT_OPTIONS = ["-R", "--seed", "--steps", "--detail", "--workers", "--fleet", "--replicate",
               "--samples-per-step"]  # fmt: skip
odd_ints = st.one_of(st.sampled_from(HUGE_INTS), st.integers(-3, 40)).map(str)
option_value = st.one_of(odd_ints, st.sampled_from(["", "x", "1.5", "nan", "-", "--", "1e9"]))


@st.composite
def command_lines(draw) -> list[str]:
    argv = ["run", "scenario.toml", "--out", "out"]
    for _ in range(draw(st.integers(1, 4))):
        option = draw(st.sampled_from([*INT_OPTIONS, "--model", "--mode", "--rerun", "--spawn"]))
        if option == "--model":
            argv += [option, draw(st.sampled_from(["vehicle", "aggregate", "x"]))]
        elif option == "--mode":
            argv += [option, draw(st.sampled_from(["physical", "aggregate", ""]))]
        elif option == "--rerun":
            argv += [option, draw(st.sampled_from(["a.rrd", "out/a.rrd", "out", "x.txt", ""]))]
        elif option == "--spawn":
            argv.append(option)
        else:
            argv += [option, draw(option_value)]
    return argv


def _options_case(tmp_path_factory, capsys, argv: list[str]) -> None:
    workdir = _fresh(tmp_path_factory)
    base = copy.deepcopy(BASES[0])
    _write(workdir, base)
    if "--spawn" in argv and "--rerun" in argv:  # the viewer must not start in a test
        argv = [a for a in argv if a != "--spawn"]
    code = run_cli(workdir, [*argv, "-q"], (0, 2), capsys)
    _count("options", code)


@settings(max_examples=DEFAULT, **_common)
@given(argv=command_lines())
def test_hostile_command_lines(tmp_path_factory, capsys, argv):
    _options_case(tmp_path_factory, capsys, argv)


@pytest.mark.slow
@settings(max_examples=SLOW, **{**_common, "derandomize": False})
@given(argv=command_lines())
def test_hostile_command_lines_large_budget(tmp_path_factory, capsys, argv):
    _options_case(tmp_path_factory, capsys, argv)


# ---------------------------------------------------------------------- the real command
def _limit_child() -> None:  # in the child, before exec: 4 GiB of address space at most
    resource.setrlimit(resource.RLIMIT_AS, (4 * 2**30, 4 * 2**30))


@settings(max_examples=4, **_common)
@given(table=scenarios())
def test_hostile_scenarios_in_a_real_process(tmp_path_factory, table):
    """The installed command in its own process, memory-limited: what in-process tests cannot
    see (a crash at exit, output at interpreter shutdown, a hang)."""
    workdir = _fresh(tmp_path_factory)
    path = _write(workdir, table)
    before = _tree(workdir, workdir / "out")
    proc = subprocess.run(
        [sys.executable, "-m", "swarmsim.cli.main", "run", str(path), "-q", "--out", "out"],
        cwd=workdir,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=_limit_child,
    )
    assert proc.returncode in (0, 2), proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert _tree(workdir, workdir / "out") == before
    _count("subprocess", proc.returncode)


def test_the_harness_sees_a_traceback_and_a_stray_file(tmp_path, capsys, monkeypatch):
    """The checks of run_cli fail where they should: an exception that escapes main(), a
    file written outside --out, an exit status out of the allowed set."""
    import swarmsim.cli.design as design_mod

    path = _write(tmp_path, BASES[0])

    def boom(args):
        raise RuntimeError("not a SwarmsimError")

    monkeypatch.setattr(design_mod, "run", boom)
    with pytest.raises(RuntimeError):
        run_cli(tmp_path, ["design", str(path)], (0, 2), capsys)

    def stray(args):
        (tmp_path / "stray.txt").write_text("x")
        return 0

    monkeypatch.setattr(design_mod, "run", stray)
    with pytest.raises(AssertionError, match="outside --out"):
        run_cli(tmp_path, ["design", str(path)], (0, 2), capsys)
    monkeypatch.setattr(design_mod, "run", lambda args: 1)
    with pytest.raises(AssertionError):
        run_cli(tmp_path, ["design", str(path)], (0, 2), capsys)


def test_the_base_scenarios_are_valid(tmp_path, capsys):
    """Every base runs (exit 0): the fuzzing starts from good files, so what it finds is the
    break it made."""
    for k, base in enumerate(BASES):
        workdir = tmp_path / str(k)
        workdir.mkdir()
        path = _write(workdir, base)
        model = ["--model", "vehicle"] if "vehicles" in base else []
        argv = ["run", str(path), "-q", "--out", str(workdir / "out"), *model]
        assert run_cli(workdir, argv, (0,), capsys) == 0
