"""The ``swarmsim`` command: one subcommand per module of :mod:`swarmsim.cli`.

Only the module of the command being run is imported: ``swarmsim --help`` and ``swarmsim
list`` then start without NumPy, SciPy, pandas, numba, matplotlib or rerun (``swarmsim bench
--suite startup`` measures it). The one-line help of each command, shown by ``swarmsim
--help``, is therefore written here, in :data:`COMMANDS`, and nowhere else.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import importlib
import os
import re
import signal
import sys
from collections.abc import Sequence

from swarmsim import __version__, results_dir, signals
from swarmsim.errors import SwarmsimError

__all__ = ["COMMANDS", "build_parser", "main", "plain_text", "select_headless_backend"]

#: ``(command, one-line help)`` in the order ``swarmsim --help`` lists them: finding a
#: scenario, running and looking at it, judging a design, comparing and sweeping, the paper,
#: then the tools. Command ``X`` is the module ``swarmsim.cli.X`` with ``register(sub)``.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("list", "list the built-in scenarios"),
    ("run", "simulate a scenario (aggregate model or vehicle level)"),
    ("plot", "plot the stock levels of a results directory"),
    ("design", "show the controller design and its certificate"),
    ("check", "check Props. 4-9 on a scenario's design (exit 0 holds, 1 violated, 2 error)"),
    ("compare", "compare the vehicle level with the aggregate model (and sweep a physical floor)"),
    ("sweep", "run a scenario over a grid of parameter values (many replicates per point)"),
    ("paper", "reproduce the paper's Figs. 9-11 and Table 1 with ensembles, and judge its claims"),
    ("study", "run a study beyond the paper and write its data, figures and report"),
    ("rerun", "record a results directory as a rerun .rrd file"),
    ("bench", "run the benchmarks (speed, memory, startup) and report them"),
)

_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`]+)`")  # :mod:`x`, :py:func:`~x.y`
_LITERAL = re.compile(r"``([^`]+)``")
_INTERPRETED = re.compile(r"`([^`]+)`")


def _role_text(m: re.Match) -> str:
    # :mod:`~a.b.c` shows as "c" in Sphinx; :mod:`a.b.c` as "a.b.c"
    return m.group(1).rsplit(".", 1)[-1] if "`~" in m.group(0) else m.group(1)


def plain_text(text: str | None) -> str | None:
    """``text`` without reStructuredText markup (roles, ``literals``, `interpreted text`):
    help texts are read in a terminal, where the markup is noise."""
    if not text:
        return text
    text = _ROLE.sub(_role_text, text)
    text = _LITERAL.sub(r"\1", text)
    return _INTERPRETED.sub(r"\1", text)


class _Subcommands:
    """What a command's ``register(sub)`` sees: ``sub.add_parser`` with the one-line help of
    :data:`COMMANDS` (the listing's one source) and a ``--quiet`` the command may define."""

    def __init__(self, sub: argparse._SubParsersAction, help_text: str) -> None:
        self._sub = sub
        self._help = help_text
        self.parser: argparse.ArgumentParser | None = None

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        kwargs["help"] = self._help
        self.parser = self._sub.add_parser(name, **kwargs)
        return self.parser


def _chosen(argv: Sequence[str]) -> str | None:
    """The command named in ``argv`` (its first argument that is not an option)."""
    names = {name for name, _ in COMMANDS}
    for arg in argv:
        if not arg.startswith("-"):
            return arg if arg in names else None
    return None


def _finish(parser: argparse.ArgumentParser) -> None:
    """Every command takes ``--quiet`` (nothing on stdout on success); help without markup."""
    if not any(a.dest == "quiet" for a in parser._actions):
        parser.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    for action in parser._actions:
        action.help = plain_text(action.help)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser of the ``swarmsim`` command.

    With ``argv`` (what :func:`main` passes), only the command ``argv`` names is imported and
    registered in full; every other one is listed by name and help alone, so that ``swarmsim
    --help`` imports no command. Without ``argv``, every command is registered (the whole
    parser, for callers that parse several command lines with it).
    """
    parser = argparse.ArgumentParser(
        prog="swarmsim",
        description=(
            "Factories moved by vehicle swarms under probability control: simulate and check "
            "stability. swarmsim COMMAND --help describes a command."
        ),
    )
    parser.add_argument("--version", action="version", version=f"swarmsim {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = None if argv is None else _chosen(argv)
    for name, help_text in COMMANDS:
        if argv is None or name == chosen:
            proxy = _Subcommands(sub, help_text)
            importlib.import_module(f"swarmsim.cli.{name}").register(proxy)
            assert proxy.parser is not None, f"swarmsim.cli.{name}.register added no parser"
            _finish(proxy.parser)
        else:
            sub.add_parser(name, help=help_text, add_help=False)
    parser.description = plain_text(parser.description)
    return parser


def select_headless_backend() -> None:
    """The command draws into files, never windows: matplotlib's Agg backend, whatever the
    environment asks for. The library never selects a backend (a notebook keeps its own);
    this is the command's choice, made before anything imports matplotlib when possible."""
    os.environ["MPLBACKEND"] = "Agg"
    matplotlib = sys.modules.get("matplotlib")
    if matplotlib is not None:  # already imported (main() called from Python)
        matplotlib.use("Agg")


def main(argv: Sequence[str] | None = None) -> int:
    signals.raise_on_sigterm()  # `kill PID` cleans up as Ctrl-C does
    select_headless_backend()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        # inside the try: importing a command's module can take a second (Ctrl-C then too)
        args = build_parser(argv).parse_args(argv)
        with contextlib.ExitStack() as stack:
            if args.quiet:
                # nothing on stdout, whatever a command would print; errors still go to
                # stderr, and the commands keep their progress messages off with args.quiet
                sink = stack.enter_context(open(os.devnull, "w"))
                stack.enter_context(contextlib.redirect_stdout(sink))
                from swarmsim.cli.quiet import QUIET  # the notes on --out, on stderr

                stack.callback(QUIET.reset, QUIET.set(True))
            return int(args.func(args) or 0)
    except SwarmsimError as exc:
        print(f"swarmsim: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader went away (`swarmsim design X | head`): not an error of swarmsim's
        # (Python would report the failed flush of stdout at exit: point it at devnull)
        with contextlib.suppress(OSError, ValueError, AttributeError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (signals.Terminated)
        return _stopped(signals.exit_status(exc))
    except Exception:
        if signals.received() is None:
            raise
        # the stop signal's KeyboardInterrupt came out as another error (signals.received)
        return _stopped(128 + signals.received())
    finally:
        results_dir.release_all()  # a command that failed before its results were in place


def _stopped(status: int) -> int:
    """Say that a stop signal ended the command; its exit status (128 + the signal)."""
    how = "terminated (SIGTERM)" if status == 128 + signal.SIGTERM else "interrupted"
    print(f"swarmsim: {how}; nothing half-written was left behind", file=sys.stderr)
    return status


def console() -> int:
    """The ``swarmsim`` executable: :func:`main`, then SIGTERM ignored while the process exits.

    Once :func:`main` has returned, the command is over (its results are in place, or it
    failed cleanly) and only the interpreter's teardown is left, which can take a moment
    (joins of worker threads). Python resets its handlers to the default action during that
    teardown, so a SIGTERM then would kill a process that did everything right (status -15
    instead of 0); there is nothing left for it to stop. Not done by :func:`main` itself:
    a program that calls it keeps its own signal handling.

    A Ctrl-C that :func:`main` answered must not also end the process as killed by SIGINT
    (status -2 instead of the 130 it returned). CPython (seen on 3.11) records a
    KeyboardInterrupt that propagates out of code run by ``exec`` of a string (which
    ``dataclasses`` and ``namedtuple`` use to define methods, so an import can be such code)
    as "the program ended on an uncaught KeyboardInterrupt", even when it is caught further
    up, and under ``python -m`` it then raises SIGINT against itself at exit. The record is
    cleared when the next ``exec`` of a string begins: an empty one, once the command is
    over, clears it.

    The objects left are then frozen (:func:`gc.freeze`), so that the interpreter's last
    garbage collections pass them over: with the compiled kernels loaded, those collections
    walked numba's object graphs for 0.6-0.8 s after every command (measured here, case 2-2),
    a third of a small run's wall time. Nothing is lost by it: every file a command writes
    is closed before :func:`main` returns, and Python flushes stdout and stderr itself.
    """
    try:
        return main()
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        exec("pass")  # resets the interpreter's note of an interrupt (see above)
        gc.freeze()  # the teardown's collections skip what is left (see above)


if __name__ == "__main__":
    sys.exit(console())
