"""The ``--rerun`` side of ``swarmsim run``: the recording of one replicate, made in this
process once the results directory is in place.

rerun is imported here, on the first recording, and never by a run without ``--rerun``.
The .rrd is written under a temporary name beside its target and renamed when complete
(:func:`swarmsim.io.atomic_path`), so a run that fails, before or while it records, leaves
no .rrd; the results it has already committed stay.
"""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

import pandas as pd

from swarmsim.errors import SwarmsimError
from swarmsim.recording.inputs import RESULT_FILES, RESULT_TABLES

__all__ = ["check_rrd_beside_results", "record_replicate"]


def check_rrd_beside_results(rrd: Path, out: Path) -> None:
    """SwarmsimError when the recording would be the results directory or one of its files."""
    # the name itself is not resolved: a symlink there is replaced, as by atomic_path
    target, results = rrd.absolute().parent.resolve() / rrd.name, out.expanduser().resolve()
    if target == results:
        raise SwarmsimError(f"--rerun = {str(rrd)!r}: the results directory; name a file")
    if target.parent == results and target.name in RESULT_FILES:
        raise SwarmsimError(
            f"--rerun = {str(rrd)!r}: a file of the results directory; name another "
            f"(not {', '.join(RESULT_FILES)})"
        )


def record_replicate(
    args: argparse.Namespace, out: Path, result, scenario, summary: dict, tables: dict
) -> Path:
    """Record replicate ``args.replicate`` of the run just written to ``out`` into
    ``args.rerun``, from what is still in memory: ``summary`` and ``tables`` as written
    (every table named, None for those the run has not, so that nothing is looked for on
    disk) and, at the vehicle level, the vehicles' state segments sampled at the ticks."""
    from swarmsim.recording.directory import record_directory  # imports rerun
    from swarmsim.recording.motion import sample_ticks, tracks_from_samples

    r = args.replicate
    chosen: dict[str, pd.DataFrame | None] = dict.fromkeys(RESULT_TABLES)
    for name, frame in tables.items():
        if isinstance(frame, pd.DataFrame):
            chosen[name] = frame[frame["replicate"] == r] if "replicate" in frame else frame
    if not isinstance(tables["trajectories"], pd.DataFrame):  # written in batches
        from swarmsim.aggregate.model import levels_frame  # loaded: it has just run

        chosen["trajectories"] = levels_frame(result.levels[r : r + 1], first=r)
    if not isinstance(tables.get("routes"), pd.DataFrame) and hasattr(result, "routes_frame"):
        routes = result.routes_frame()  # written in batches too
        chosen["routes"] = routes[routes["replicate"] == r]
    tracks = None
    if hasattr(result, "position_samples"):  # the vehicle level: exact, at every tick
        ticks = sample_ticks(summary["steps"], args.samples_per_step)
        tracks = tracks_from_samples(result.position_samples(r, ticks))
    created = [d for d in args.rerun.absolute().parents if not d.exists()]  # deepest first
    try:
        return record_directory(
            out,
            args.rerun,
            replicate=r,
            samples_per_step=args.samples_per_step,
            spawn=args.spawn,
            scenario=scenario,
            tables=chosen,
            vehicle_tracks=tracks,
            summary=summary,
        )
    except BaseException:  # the .rrd is gone already; so go the folders made for it
        for directory in created:
            with contextlib.suppress(OSError):  # one holding anything else stays
                directory.rmdir()
        raise
