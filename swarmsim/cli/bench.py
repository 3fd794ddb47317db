"""``swarmsim bench``: the speed and memory benchmarks, measured side by side in one run.

Each suite is one module registered in ``swarmsim.bench.SUITES``, with
``run_benchmarks(quick) -> list[dict]``; each entry has ``name``, ``value``, ``unit``,
``target`` (or None), ``ok`` (or None), ``note``.
"""

from __future__ import annotations

import argparse
import importlib
import platform
import sys
import time
from pathlib import Path

from swarmsim.bench import SUITES
from swarmsim.io import write_json

__all__ = ["SUITES", "register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", description=__doc__)
    p.add_argument(
        "--suite",
        nargs="*",
        choices=list(SUITES),
        default=list(SUITES),
        help="suites to run (default all)",
    )
    p.add_argument(
        "--quick", action="store_true", help="smaller sizes, for a smoke test (targets not judged)"
    )
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the results as JSON")
    p.set_defaults(func=run)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    if args.json is not None:  # before the benchmarks, and never a results file
        from swarmsim.results_dir import check_file_target

        check_file_target(args.json, "--json")
    rows: list[dict] = []
    t0 = time.perf_counter()
    for suite in args.suite:
        mod = importlib.import_module(SUITES[suite])
        for row in mod.run_benchmarks(quick=args.quick):
            row = {"suite": suite, **row}
            rows.append(row)
            ok = row.get("ok")
            mark = "  " if ok is None else ("ok" if ok else "MISS")
            tgt = "" if row.get("target") is None else f" (target {row['target']})"
            print(
                f"[{mark:>4}] {suite:<10} {row['name']:<48} {_fmt(row['value']):>12} {row['unit']}{tgt}  {row.get('note', '')}"
            )
            sys.stdout.flush()
    info = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "quick": args.quick,
        "wall_s": time.perf_counter() - t0,
    }
    if args.json:
        write_json({"info": info, "results": rows}, args.json)
    missed = [r for r in rows if r.get("ok") is False]
    return 1 if missed and not args.quick else 0
