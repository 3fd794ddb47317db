"""Shared pieces of the subcommands: scenario loading, progress bars, result directories."""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from tqdm import tqdm

from swarmsim.errors import SwarmsimError
from swarmsim.scenario import load_scenario, resolve_scenario
from swarmsim.scenario.model import Scenario

__all__ = ["add_scenario_argument", "load", "progress_bar", "staged_directory"]


def add_scenario_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="a scenario file (TOML) or a built-in name such as paper/case-2-3 (see `swarmsim list`)",
    )


def load(name_or_path: str) -> Scenario:
    """Load a scenario file or a built-in scenario by name."""
    return load_scenario(resolve_scenario(name_or_path))


@contextlib.contextmanager
def progress_bar(total: int, desc: str, quiet: bool) -> Iterator:
    """A tqdm bar on stderr, silent with ``--quiet`` or when stderr is not a TTY.

    Yields a callable ``update(n)`` (thread-safe, as tqdm is).
    """
    disable = quiet or not sys.stderr.isatty()
    with tqdm(
        total=total,
        desc=desc,
        unit="rep-step",
        unit_scale=True,
        disable=disable,
        file=sys.stderr,
        leave=False,
    ) as bar:
        yield bar.update


@contextlib.contextmanager
def staged_directory(target: str | os.PathLike) -> Iterator[Path]:
    """A fresh staging directory beside ``target`` that replaces ``target`` on success.

    Each file of a run is written into the staging directory; only when the whole run has
    succeeded is the directory swapped in. A failed or interrupted run leaves ``target``
    as it was (earlier results stay intact) and removes the staging directory.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.exists() and not target.is_dir():
        raise SwarmsimError(f"--out {target}: exists and is not a directory")
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(stage, 0o777 & ~umask)  # mkdtemp makes it 0700; results are ordinary folders
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.{os.getpid()}.old"
        os.replace(target, old)
    os.replace(stage, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
