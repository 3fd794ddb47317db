"""``swarmsim sweep``: run a scenario over the points of a sweep file, resumably."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from swarmsim.errors import SwarmsimError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        description=(
            "Run the points of SWEEP.toml (a base scenario, a [grid] of dotted scenario keys "
            "and/or [[points]], replicates, seed) and write DIR/points.csv, DIR/points.parquet, "
            "DIR/points/<point>/ and DIR/manifest.json. Started again with the same command, "
            "an interrupted sweep skips the points it finished. Exit status 0 when every point "
            "succeeded, 1 when some failed."
        ),
    )
    p.add_argument(
        "sweep_file",
        metavar="SWEEP.toml",
        type=Path,
        help="a sweep file, or a shipped example such as sweeps/gain-deadzone",
    )
    p.add_argument("--out", type=Path, help="results directory (default results/sweeps/<name>)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        help="local worker processes (default: one per core; 1 runs in this process)",
    )
    where.add_argument(
        "--dask",
        metavar="ADDRESS",
        help="run on Dask: 'local' starts a LocalCluster, tcp://HOST:PORT uses a scheduler",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar, no report")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from swarmsim.processes import cores, forkserver_started

    if args.workers is not None and args.workers < 1:
        raise SwarmsimError(f"--workers = {args.workers}: must be >= 1")
    if args.dask is None and (args.workers or cores()) > 1:
        # the local pool's forkserver, started first thing: its imports and its loading of
        # the kernels (2 s or more) run beside this process's own, not after them
        with forkserver_started():
            return _run(args)
    return _run(args)


def _run(args: argparse.Namespace) -> int:
    from swarmsim.sweep import load_sweep, run_sweep

    spec = load_sweep(args.sweep_file)
    out = args.out or Path("results") / "sweeps" / args.sweep_file.stem
    t0 = time.perf_counter()
    progress = not args.quiet and sys.stderr.isatty()
    result = run_sweep(spec, out, workers=args.workers, dask=args.dask, progress=progress)
    wall = time.perf_counter() - t0
    if not args.quiet:
        pts = result.points
        done = int((pts["state"] == "done").sum())
        print(
            f"{args.sweep_file}: {done} of {len(pts)} point(s) done, {spec.replicates} "
            f"replicate(s) each, {spec.model} model, {wall:.1f} s; results in {out}/ "
            "(points.csv, points.parquet, points/<point>/, manifest.json)"
        )
    for _, row in result.failed.iterrows():
        over = spec.points[int(row["point"])].overrides
        text = ", ".join(f"{k} = {v!r}" for k, v in over.items())
        print(
            f"swarmsim sweep: point {row['point']} ({text}) failed: {row['error']}", file=sys.stderr
        )
    return 0 if result.ok else 1
