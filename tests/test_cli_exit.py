"""The command's exit: once :func:`swarmsim.cli.main.main` has returned, ``console()``
freezes the objects left (``gc.freeze``), so that the interpreter's last collections do not
walk numba's object graphs (0.6-0.8 s after every command that loaded the kernels). The
time itself is not measured here (machines are shared); these tests hold that the freeze
happens and that nothing a command writes or prints is lost by it."""

from __future__ import annotations

import json
import subprocess
import sys

#: Runs ``swarmsim ARGS`` through ``console()`` as the executable does, then reports on
#: stderr how many objects the collector holds frozen.
_THROUGH_CONSOLE = """
import gc, sys
from swarmsim.cli.main import console
sys.argv = ["swarmsim", *sys.argv[1:]]
try:
    code = console()
finally:
    print("frozen", gc.get_freeze_count(), file=sys.stderr)
sys.exit(code)
"""


def _console(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", _THROUGH_CONSOLE, *args], capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip


def _frozen(done: subprocess.CompletedProcess) -> int:
    return int(done.stderr.strip().splitlines()[-1].split()[1])


def test_the_objects_left_are_frozen_after_a_command(tmp_path):
    out = tmp_path / "run"
    done = _console("run", "paper/case-2-2", "-R", "3", "--steps", "20", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert _frozen(done) > 10_000  # numba, numpy, pandas: far more than a bare interpreter
    # what the command wrote and printed is whole
    summary = json.loads((out / "summary.json").read_text())
    assert summary["replicates"] == 3
    assert f"{out}" in done.stdout


def test_a_failed_command_is_frozen_too_and_says_why(tmp_path):
    done = _console("run", str(tmp_path / "missing.toml"))
    assert done.returncode == 2
    assert "missing.toml" in done.stderr
    assert _frozen(done) > 0


def test_nothing_is_frozen_before_the_command_ends():
    """The freeze belongs to the exit: a program that calls ``main()`` keeps its collector
    as it was (the probe above would count the freeze of any caller)."""
    code = (
        "import gc\n"
        "from swarmsim.cli.main import main\n"
        "main(['list'])\n"
        "print(gc.get_freeze_count())\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "0"
