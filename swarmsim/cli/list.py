"""``swarmsim list``: the built-in scenarios, with their descriptions."""

from __future__ import annotations

import argparse

from swarmsim.scenario import builtin_names, load_scenario, resolve_scenario

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("list", help="list the built-in scenarios", description=__doc__)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    for name in builtin_names():
        sc = load_scenario(resolve_scenario(name))
        print(f"{name:<48} {sc.description}")
    return 0
