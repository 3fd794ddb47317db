"""Validation of what a recording is made from: arrays and result-file frames.

Every check raises :class:`RecordingError` naming the source (a file or argument), the key
(column or argument), the bad value and what is allowed.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarmsim.errors import SwarmsimError

__all__ = [
    "EVENT_COLUMNS",
    "EVENT_KINDS",
    "MAX_SAMPLES_PER_STEP",
    "POSITION_COLUMNS",
    "RESULT_FILES",
    "RESULT_TABLES",
    "ROUTE_COLUMNS",
    "SEGMENT_COLUMNS",
    "TRIP_COLUMNS",
    "RecordingError",
    "check_frame",
    "check_levels",
    "check_rrd_target",
    "check_samples_per_step",
    "check_series",
    "one_replicate",
]

#: Largest ``--samples-per-step`` the command line takes: far beyond what a viewer shows
#: (a frame every 10 ms of a step played at 1 s), and memory grows with it (ticks x vehicles).
MAX_SAMPLES_PER_STEP = 100
#: The result files a recording reads (docs/architecture.md), without ``.parquet``.
RESULT_TABLES = ("trajectories", "routes", "positions", "segments", "trips", "events")
#: Every file ``swarmsim run`` may write into a results directory (a recording must not
#: take one of these names there).
RESULT_FILES = (*(f"{name}.parquet" for name in RESULT_TABLES), "summary.json", "scenario.toml")
ROUTE_COLUMNS = ("step", "route", "u_c", "u_a")
POSITION_COLUMNS = ("time", "vehicle", "x", "y", "state", "route")
SEGMENT_COLUMNS = ("vehicle", "t0", "t1", "state", "route", "ax", "ay", "bx", "by")
TRIP_COLUMNS = ("vehicle", "route", "origin", "destination", "kind", "depart", "arrive")
EVENT_COLUMNS = ("time", "kind", "text")
#: Event kinds of ``events.parquet`` (docs/architecture.md).
EVENT_KINDS = ("disturbance", "breakdown", "repair", "lost_dispatch")


class RecordingError(SwarmsimError, ValueError):
    """Bad input to a recording; the message names source, key, value and what is allowed."""

    def __init__(self, source: str, key: str, value: Any, allowed: str) -> None:
        self.source, self.key, self.value, self.allowed = source, key, value, allowed
        super().__init__(f"{source}: {key} = {value!r}: {allowed}")

    def __reduce__(self):
        # picklable with its fields (e.g. raised in a worker process)
        return (type(self), (self.source, self.key, self.value, self.allowed))


def check_samples_per_step(value: int, source: str) -> int:
    """``value`` if it is a whole number of samples per step in 1..MAX_SAMPLES_PER_STEP."""
    if not 1 <= value <= MAX_SAMPLES_PER_STEP:
        raise RecordingError(
            source, "--samples-per-step", value, f"an integer in 1..{MAX_SAMPLES_PER_STEP}"
        )
    return value


def check_rrd_target(path: str | os.PathLike, source: str, key: str) -> Path:
    """``path`` as a Path if a recording can be written there: not a directory, under a
    writable directory (missing directories on the way are created when writing).

    Checked before a run simulates (``swarmsim run --rerun``), so that a bad path costs
    nothing, and again by :func:`~swarmsim.recording.record.record_run`.
    """
    target = Path(path)
    if target.is_dir():
        raise RecordingError(source, key, str(target), "a file path for the .rrd, not a directory")
    parent = target.absolute().parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise RecordingError(
            source, key, str(target), f"a path under a directory ({parent} is a file)"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RecordingError(
            source, key, str(target), f"a path under a writable directory ({parent} is not)"
        )
    return target


def check_levels(levels: Any, steps: Any, n_buffers: int) -> tuple[np.ndarray, int]:
    """``levels`` as a finite float ``(T+1, 2N)`` array and ``steps`` as the int ``T``."""
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise RecordingError("record_run", "steps", steps, "an integer >= 1 (control steps T)")
    arr = np.asarray(levels, dtype=float)
    want = (int(steps) + 1, n_buffers)
    if arr.shape != want:
        raise RecordingError(
            "record_run", "levels.shape", arr.shape, f"{want}: steps 0..T by 2N buffers"
        )
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise RecordingError("record_run", f"levels[{r}, {c}]", arr[r, c], "a finite level")
    return arr, int(steps)


def check_series(name: str, values: Any, length: int) -> np.ndarray:
    """An optional per-step series as a finite float ``(length,)`` array."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (length,):
        raise RecordingError(
            "record_run", f"{name}.shape", arr.shape, f"({length},): one value per step 0..T"
        )
    if not np.isfinite(arr).all():
        raise RecordingError("record_run", name, arr[~np.isfinite(arr)][0], "finite values")
    return arr


def one_replicate(frame: pd.DataFrame, source: str) -> pd.DataFrame:
    """``frame`` if it holds at most one replicate; a frame mixing replicates is an error."""
    if "replicate" in frame.columns:
        reps = pd.unique(frame["replicate"])
        if reps.size > 1:
            raise RecordingError(
                source,
                "replicate",
                sorted(reps.tolist())[:5],
                "a single replicate (select one first)",
            )
    return frame


def check_frame(frame: Any, source: str, columns: Iterable[str]) -> pd.DataFrame:
    """A pandas DataFrame with the given columns, of one replicate."""
    if not isinstance(frame, pd.DataFrame):
        raise RecordingError(source, "type", type(frame).__name__, "a pandas DataFrame")
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise RecordingError(
            source, "columns", sorted(frame.columns), f"must include {', '.join(missing)}"
        )
    return one_replicate(frame, source)
