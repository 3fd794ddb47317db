"""Benchmarks of the command's start: ``swarmsim --help`` and ``swarmsim list`` in fresh
processes, against the interpreter's own start, side by side.

Each command runs ``REPEATS`` times (``QUICK_REPEATS`` with ``--quick``), taking turns with
the bare interpreter and with a process that imports every command's module (what
``swarmsim --help`` cost before it imported only the command being run), and the median wall
time is kept (the machine is shared: the median is
steadier than the mean and, unlike the minimum, honest about a typical start). The target is
issue 11's: both commands answer in under :data:`TARGET_S` seconds. The rows also name the
heavy libraries each command imported, which should be none (tests/test_cli_startup.py
holds it).

The command's exit is timed too: from the moment a small run (case 2-2, 100 replicates,
the compiled kernels loaded) returns to the end of its process, through ``console()`` as
the executable runs it, and, taking turns with it, through ``main()`` alone, whose exit
lets the interpreter's last collections walk every object left (what every command paid
until session 8; ``console()`` now freezes them first).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

from swarmsim.bench import bench_row

__all__ = ["HEAVY", "TARGET_S", "command_start", "run_benchmarks"]

#: ``swarmsim --help`` and ``swarmsim list`` must answer within this, seconds.
TARGET_S = 0.5
#: Libraries the two commands must not import (each takes 0.1-0.5 s to load).
HEAVY = ("numpy", "scipy", "pandas", "numba", "matplotlib", "rerun", "networkx", "tqdm")
REPEATS = 9
QUICK_REPEATS = 3

# Runs the command as the console script does, then reports which heavy libraries it loaded
# (on stderr, so that the command's own output stays apart).
_PROBE = """
import sys
from swarmsim.cli.main import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
print(",".join(m for m in {heavy!r} if m in sys.modules), file=sys.stderr)
sys.exit(code or 0)
"""


_ALL_COMMANDS = (
    "import importlib\n"
    "from swarmsim.cli.main import COMMANDS\n"
    "for name, _ in COMMANDS:\n"
    "    importlib.import_module(f'swarmsim.cli.{name}')\n"
)


# Runs a command through console() (the executable) or main() alone, and prints on stderr
# the time at which it returned; the process's end is timed by the caller.
_EXIT_PROBE = """
import sys, time
from swarmsim.cli.main import {entry}
sys.argv = ["swarmsim", *{argv!r}]
code = {entry}({args})
print(repr(time.time()), file=sys.stderr)
sys.exit(code or 0)
"""


def _exit_time(entry: str, argv: list[str]) -> float:
    """Seconds from the command's return to the end of its process."""
    args = "" if entry == "console" else repr(argv)
    code = _EXIT_PROBE.format(entry=entry, argv=argv, args=args)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    ended = time.time()
    if done.returncode != 0:
        raise RuntimeError(f"swarmsim {' '.join(argv)} failed: {done.stderr.strip()[-500:]}")
    return ended - float(done.stderr.strip().splitlines()[-1])


def _wall(cmd: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    return time.perf_counter() - t0, done


def command_start(argv: list[str]) -> list[str]:
    """The fresh-process command line that runs ``swarmsim <argv>`` and reports its imports."""
    return [sys.executable, "-c", _PROBE.format(argv=argv, heavy=HEAVY)]


def run_benchmarks(quick: bool = False) -> list[dict[str, Any]]:
    repeats = QUICK_REPEATS if quick else REPEATS
    commands = {"--help": ["--help"], "list": ["list"]}
    walls: dict[str, list[float]] = {name: [] for name in commands}
    bare: list[float] = []
    everything: list[float] = []
    imported: dict[str, str] = {}
    for _ in range(repeats):  # taking turns: a busy spell of the machine hits all alike
        bare.append(_wall([sys.executable, "-c", "pass"])[0])
        everything.append(_wall([sys.executable, "-c", _ALL_COMMANDS])[0])
        for name, argv in commands.items():
            wall, done = _wall(command_start(argv))
            if done.returncode != 0:
                raise RuntimeError(f"swarmsim {name} failed: {done.stderr.strip()[-500:]}")
            walls[name].append(wall)
            imported[name] = done.stderr.strip().splitlines()[-1] if done.stderr.strip() else ""
    exits: dict[str, list[float]] = {"console": [], "main": []}
    with tempfile.TemporaryDirectory(prefix="swarmsim-bench-") as tmp:
        run = ["run", "paper/case-2-2", "-R", "100", "-q", "--out", f"{tmp}/run"]
        for _ in range(repeats):
            for entry, times in exits.items():
                times.append(_exit_time(entry, run))
    base = statistics.median(bare)
    rows = [
        bench_row(
            "python -c pass (the interpreter's start)",
            base,
            "s",
            note=f"median of {repeats}",
        )
    ]
    rows.append(
        bench_row(
            "every command module imported (reference)",
            statistics.median(everything),
            "s",
            note=f"median of {repeats}; what --help paid when it imported them all",
        )
    )
    for name in commands:
        med = statistics.median(walls[name])
        heavy = imported[name] or "none"
        rows.append(
            bench_row(
                f"swarmsim {name} start",
                med,
                "s",
                target=f"< {TARGET_S} s",
                ok=None if quick else med < TARGET_S,
                note=f"median of {repeats}, {med / base:.1f}x the interpreter's; "
                f"heavy imports: {heavy}",
            )
        )
    on_exit, bare_exit = statistics.median(exits["console"]), statistics.median(exits["main"])
    rows.append(
        bench_row(
            "swarmsim run (case 2-2, R=100) exit",
            on_exit,
            "s",
            note=f"median of {repeats}: from the command's return to its process's end; "
            f"without the freeze (main() alone, taking turns) {bare_exit:.2f} s",
        )
    )
    return rows
