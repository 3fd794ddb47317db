"""The ``--rerun`` side of ``swarmsim run``: where the recording is written first, what
is sent to the recorder, and how it is put in place once the results directory is.

The recorder (:mod:`swarmsim.recording.background`) writes the .rrd under a hidden pending
name while the parent writes the results; the parent renames it only after the results
directory has been committed, so that a run that fails leaves neither.
"""

from __future__ import annotations

import argparse
import os
import uuid
from pathlib import Path

import pandas as pd

from swarmsim.errors import SwarmsimError
from swarmsim.recording.inputs import RESULT_FILES, RESULT_TABLES

__all__ = [
    "check_rrd_beside_results",
    "commit_recording",
    "missing_directories",
    "pending_name",
    "record_replicate",
    "recording_job",
]


def check_rrd_beside_results(rrd: Path, out: Path) -> None:
    """SwarmsimError when the recording would be the results directory or one of its files."""
    target, results = _real(rrd), out.expanduser().resolve()
    if target == results:
        raise SwarmsimError(f"--rerun = {str(rrd)!r}: the results directory; name a file")
    if target.parent == results and target.name in RESULT_FILES:
        raise SwarmsimError(
            f"--rerun = {str(rrd)!r}: a file of the results directory; name another "
            f"(not {', '.join(RESULT_FILES)})"
        )


def _real(path: Path) -> Path:
    """``path`` with its directory resolved; the name itself is not (a symlink there is
    replaced, as by :func:`swarmsim.io.atomic_path`)."""
    return path.absolute().parent.resolve() / path.name


def pending_name(rrd: Path, out: Path) -> Path:
    """Where the recorder writes the .rrd first: beside the target, or beside the results
    directory when the target lies inside it (that directory is replaced whole when the
    results are committed, and a file written into it meanwhile would go with it)."""
    target, results = _real(rrd), out.expanduser().resolve()
    where = results.parent if target.is_relative_to(results) else target.parent
    return where / f".{rrd.name}.{uuid.uuid4().hex[:12]}.pending.rrd"


def missing_directories(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, deepest first."""
    return [d for d in path.parents if not d.exists()]


def commit_recording(pending: Path, rrd: Path) -> None:
    """Move the finished recording to ``rrd`` (the same file system: see pending_name)."""
    try:
        rrd.parent.mkdir(parents=True, exist_ok=True)  # e.g. a folder inside --out
        os.replace(pending, rrd)
    except OSError as exc:
        raise SwarmsimError(
            f"--rerun = {str(rrd)!r}: the recording could not be moved into place "
            f"({exc.strerror or exc}); the results are complete, `swarmsim rerun` records them"
        ) from None


def recording_job(args: argparse.Namespace, result, scenario, summary: dict, tables: dict):
    """The keyword arguments of :func:`record_replicate` for ``args.replicate``: only that
    replicate's rows (they travel to the recorder process), every table named (None for
    those the run has not: nothing is looked for on disk, where an earlier run's files may
    still lie), and the vehicles' state segments instead of their positions."""
    r = args.replicate
    segments = result.segments(r) if hasattr(result, "segments") else None
    chosen: dict[str, pd.DataFrame | None] = dict.fromkeys(RESULT_TABLES)
    for name, frame in tables.items():
        if isinstance(frame, pd.DataFrame):
            chosen[name] = frame[frame["replicate"] == r] if "replicate" in frame else frame
    if not isinstance(tables["trajectories"], pd.DataFrame):  # written in batches
        from swarmsim.aggregate.model import levels_frame  # loaded: it has just run

        chosen["trajectories"] = levels_frame(result.levels[r : r + 1], first=r)
    if segments is not None:
        chosen.pop("positions")  # drawn from the segments: not sent
        chosen.pop("segments")  # sent as they are, not as a table
    return {
        "replicate": r,
        "samples_per_step": args.samples_per_step,
        "spawn": args.spawn,
        "scenario": scenario,
        "summary": summary,
        "tables": chosen,
        "segments": segments,
        "steps": summary["steps"],
    }


def record_replicate(
    out: Path,
    rrd: Path,
    *,
    replicate: int,
    samples_per_step: int,
    spawn: bool,
    scenario,
    summary: dict,
    tables: dict[str, pd.DataFrame | None],
    segments: list | None,
    steps: int,
) -> Path:
    """The ``--rerun`` recording of one replicate of the run whose results go to ``out``.

    ``summary`` and ``tables`` are the run's summary and result tables, still in memory
    (nothing is read from ``out``, which the recorder process may see half-written);
    ``segments`` the vehicles' state segments of that replicate (vehicle level), sampled
    here at ``samples_per_step``. Runs in the recorder process when there is one, so it
    takes only picklable arguments.
    """
    from swarmsim.recording import record_directory
    from swarmsim.recording.motion import sample_ticks, tracks_from_samples
    from swarmsim.vehicles.positions import sample_segments

    tracks = None
    if segments is not None:
        ticks = sample_ticks(steps, samples_per_step)
        tracks = tracks_from_samples(sample_segments(segments, ticks))
    return record_directory(
        out,
        rrd,
        replicate=replicate,
        samples_per_step=samples_per_step,
        spawn=spawn,
        scenario=scenario,
        tables=tables,
        vehicle_tracks=tracks,
        summary=summary,
    )
