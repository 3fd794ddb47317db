"""``swarmsim bench``: every suite is one module registered in one table."""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import swarmsim
from swarmsim.bench import SUITES
from swarmsim.cli import bench as cli_bench


def test_every_registered_suite_is_a_module_with_run_benchmarks():
    for name, module in SUITES.items():
        mod = importlib.import_module(module)
        assert callable(mod.run_benchmarks), name


def test_the_command_offers_exactly_the_registered_suites():
    parser = argparse.ArgumentParser()
    cli_bench.register(parser.add_subparsers())
    args = parser.parse_args(["bench"])
    assert args.suite == list(SUITES)


def test_simulation_packages_hold_no_benchmarks():
    """The benchmarks live in swarmsim/bench/."""
    root = Path(swarmsim.__file__).parent
    strays = {
        p.relative_to(root).as_posix()
        for p in root.rglob("*bench*.py")
        if p.parent.name not in ("bench", "cli")
    }
    assert strays == set(), strays
