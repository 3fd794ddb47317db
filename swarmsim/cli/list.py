"""``swarmsim list``: the built-in scenarios, with their descriptions."""

from __future__ import annotations

import argparse
import tomllib

from swarmsim.scenario.builtin import builtin_names, builtin_root

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", description=__doc__)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Only each file's description is read (tomllib): validating the scenarios would import
    # NumPy, SciPy and networkx, and `swarmsim list` is meant to answer at once. The built-in
    # files are validated by the test suite (tests/test_scenario_files.py).
    root = builtin_root()  # found once (builtin_names() walks the folder)
    for name in builtin_names():
        table = tomllib.loads((root / f"{name}.toml").read_text(encoding="utf-8"))
        print(f"{name:<48} {table.get('description', '')}")
    return 0
