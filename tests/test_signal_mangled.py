"""A stop signal whose KeyboardInterrupt comes out as another error still ends the command
as stopped (exit 130 for SIGINT, 143 for SIGTERM), not as a crash (exit 1 with a traceback).

Seen in CI: a SIGINT during pyarrow's import of ``_ssl`` (inside a C extension's init) came
out of the import as ``TypeError: expected a message argument``. The commands below do what
such an import does: the signal arrives, and the interrupt is turned into another error."""

from __future__ import annotations

import argparse
import os
import signal

import pytest

from swarmsim.cli import main as cli


@pytest.fixture
def handlers():
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def _command(signum: int, *, mangle: bool):
    def run(args):
        try:
            os.kill(os.getpid(), signum)  # its handler runs here, in the main thread
        except KeyboardInterrupt:
            if mangle:
                raise TypeError("expected a message argument") from None
            raise
        if not mangle:
            raise AssertionError("the signal's handler never ran")
        raise TypeError("a plain bug, no signal")

    return run


def _main(monkeypatch, func) -> int:
    class Parser:
        def parse_args(self, argv):
            return argparse.Namespace(quiet=False, func=func)

    monkeypatch.setattr(cli, "build_parser", lambda argv: Parser())
    return cli.main(["anything"])


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_mangled_interrupt_exits_as_stopped(monkeypatch, handlers, capsys, signum, status):
    assert _main(monkeypatch, _command(signum, mangle=True)) == status
    assert "nothing half-written" in capsys.readouterr().err


def test_a_plain_interrupt_still_exits_130(monkeypatch, handlers):
    assert _main(monkeypatch, _command(signal.SIGINT, mangle=False)) == 130


def test_an_error_without_a_signal_is_still_raised(monkeypatch, handlers):
    def broken(args):
        raise TypeError("a plain bug")

    with pytest.raises(TypeError, match="a plain bug"):
        _main(monkeypatch, broken)


def test_a_signal_of_an_earlier_command_is_forgotten(monkeypatch, handlers):
    assert _main(monkeypatch, _command(signal.SIGINT, mangle=True)) == 130

    def broken(args):
        raise TypeError("a plain bug")

    with pytest.raises(TypeError, match="a plain bug"):
        _main(monkeypatch, broken)


#: ``python -m`` of a module whose command is interrupted inside ``exec`` of a string (as an
#: import that defines a dataclass can be) and answers the interrupt as a stop.
INTERRUPTED_IN_EXEC = """
import argparse, sys
from swarmsim.cli import main as cli

def run(args):
    exec("raise KeyboardInterrupt")  # a Ctrl-C while an exec'd definition runs

class Parser:
    def parse_args(self, argv):
        return argparse.Namespace(quiet=False, func=run)

cli.build_parser = lambda argv: Parser()
sys.exit(cli.console())
"""


def test_an_interrupt_inside_exec_exits_130_not_killed_by_sigint(tmp_path):
    # Seen in CI's fault suite: `python -m swarmsim.cli.main` stopped by SIGINT while writing
    # printed that it was interrupted and returned 130, yet ended killed by SIGINT (-2):
    # CPython remembered the interrupt that left an exec and re-raised the signal at exit.
    import subprocess
    import sys

    (tmp_path / "interrupted_in_exec.py").write_text(INTERRUPTED_IN_EXEC)
    done = subprocess.run(
        [sys.executable, "-m", "interrupted_in_exec"], cwd=tmp_path, capture_output=True,
        text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 130, done.stderr
    assert "interrupted; nothing half-written" in done.stderr
