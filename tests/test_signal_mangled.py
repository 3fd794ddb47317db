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
