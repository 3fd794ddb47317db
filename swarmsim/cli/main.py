"""The ``swarmsim`` command: one subcommand per module of :mod:`swarmsim.cli`."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
from collections.abc import Sequence

from swarmsim import results_dir, signals
from swarmsim.errors import SwarmsimError

__all__ = ["COMMANDS", "build_parser", "main"]

#: Subcommand modules, in the order ``swarmsim --help`` lists them.
COMMANDS = ("run", "sweep", "design", "plot", "list", "bench", "check", "compare", "paper", "study", "rerun")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmsim",
        description="Factories moved by vehicle swarms under probability control: simulate and check stability.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"swarmsim.cli.{name}").register(sub)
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
    try:
        # inside the try: importing the subcommands takes most of a second (Ctrl-C then too)
        args = build_parser().parse_args(argv)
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
        how = "terminated (SIGTERM)" if isinstance(exc, signals.Terminated) else "interrupted"
        print(f"swarmsim: {how}; nothing half-written was left behind", file=sys.stderr)
        return signals.exit_status(exc)
    finally:
        results_dir.release_all()  # a command that failed before its results were in place


if __name__ == "__main__":
    sys.exit(main())
