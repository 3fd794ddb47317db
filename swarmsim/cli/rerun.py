"""``swarmsim rerun``: a rerun recording (.rrd) of a results directory already on disk."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "rerun",
        description=(
            "Record one replicate of the run in DIR as a rerun recording: the factory graph, the "
            "floor with the moving vehicles (or units in transit), stock levels, route signals, "
            "spread and storage function V, and events, on the timelines step and sim_time. "
            "Open it with `rerun FILE.rrd`. No viewer is started unless --spawn is given."
        ),
    )
    p.add_argument(
        "dir", type=Path, metavar="DIR", help="a results directory written by `swarmsim run`"
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="FILE.rrd",
        help="recording to write (default DIR/recording.rrd)",
    )
    p.add_argument("--replicate", type=int, default=0, help="the replicate recorded (default 0)")
    p.add_argument(
        "--samples-per-step",
        type=int,
        default=4,
        help="position samples per control step (default 4)",
    )
    p.add_argument("--spawn", action="store_true", help="open the recording in the rerun viewer")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Imported here: rerun takes about half a second to import, which other commands skip.
    from swarmsim.recording import record_directory
    from swarmsim.recording.inputs import (
        RESULT_FILES,
        RecordingError,
        check_rrd_target,
        check_samples_per_step,
    )
    from swarmsim.results_dir import check_file_target

    out = args.out if args.out is not None else args.dir / "recording.rrd"
    check_rrd_target(out, "swarmsim rerun", "--out")
    if out.absolute().parent.resolve() == args.dir.resolve() and out.name in RESULT_FILES:
        raise RecordingError(
            "swarmsim rerun", "--out", str(out), f"a name other than {', '.join(RESULT_FILES)}"
        )
    check_file_target(out, "--out")  # nor a file of any other results directory
    check_samples_per_step(args.samples_per_step, "swarmsim rerun")
    path = record_directory(
        args.dir,
        out,
        replicate=args.replicate,
        samples_per_step=args.samples_per_step,
        spawn=args.spawn,
    )
    if not args.quiet:
        print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB); open it with: rerun {path}")
        detailed = _detailed_replicates(args.dir / "routes.parquet")
        if detailed is not None and args.replicate not in detailed:
            print(
                f"  note: replicate {args.replicate} kept no detail (route signals, vehicles or "
                f"units in transit): only its stocks are recorded; detailed replicates: "
                f"{', '.join(map(str, detailed)) or 'none'} (swarmsim run --detail K ...)"
            )
    return 0


def _detailed_replicates(routes: Path) -> list[int] | None:
    """The replicates with route signals in ``routes.parquet`` (None without the file)."""
    if not routes.is_file():
        return None
    import pandas as pd

    return sorted(
        int(r) for r in pd.unique(pd.read_parquet(routes, columns=["replicate"])["replicate"])
    )
