"""A sweep's output directory: one directory per finished point, a manifest, the points table.

Layout::

    DIR/manifest.json      the sweep file, seed, swarmsim version, each point's state
    DIR/points.csv         one row per point: point, swept keys, metrics with 95% CIs, state
    DIR/points.parquet     the same table
    DIR/points/<p>/        what `swarmsim run` writes for the point (or its reduced statistics),
                           plus metrics.parquet (per replicate) and point.json (its row)

A point's directory is written into a staging directory beside it and renamed into place
when complete (atomic), so a point directory that exists is a finished point whatever
happened to the process; staging left by a killed sweep is removed when it starts again.
The manifest is rewritten atomically after every change of a point's state.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarmsim.errors import SwarmsimError
from swarmsim.io import remove_temporaries, write_json, write_parquet, write_text
from swarmsim.sweep.spec import Point, SweepSpec

__all__ = ["MANIFEST", "SweepStore"]

MANIFEST = "manifest.json"
POINT_MARKER = "point.json"


def _version() -> str:
    import swarmsim

    return swarmsim.__version__


class SweepStore:
    """The directory ``out`` of the sweep ``spec`` (created, or resumed when it holds an
    earlier, interrupted run of the same sweep)."""

    def __init__(self, out: str | os.PathLike, spec: SweepSpec) -> None:
        self.out = Path(out)
        self.spec = spec
        self.points_dir = self.out / "points"
        self._lock_fd: int | None = None

    # ------------------------------------------------------------------ opening
    def open(self) -> None:
        """:meth:`check`, then create ``out``, take its lock and remove staging and temporary
        files left by a killed run."""
        self.check()
        self.points_dir.mkdir(parents=True, exist_ok=True)
        self._lock()
        for stale in self.points_dir.glob(".*.partial"):
            shutil.rmtree(stale, ignore_errors=True)
        # files a SIGKILL caught half-written (the manifest, points.csv)
        remove_temporaries(self.out)
        remove_temporaries(self.points_dir)

    def check(self) -> None:
        """SwarmsimError unless ``out`` is absent, empty or this sweep's (changes nothing)."""
        out = self.out
        if out.exists() and not out.is_dir():
            raise SwarmsimError(f"--out {out}: exists and is not a directory")
        if out.is_dir() and any(out.iterdir()):
            manifest = out / MANIFEST
            if not manifest.is_file():
                raise SwarmsimError(
                    f"--out {out}: exists and holds files that are not a sweep's results (no "
                    f"{MANIFEST}); name a new or empty directory"
                )
            try:
                old = json.loads(manifest.read_text())
            except (OSError, ValueError) as exc:
                raise SwarmsimError(f"{manifest}: unreadable ({exc}); name another --out") from None
            if old.get("fingerprint") != self.spec.fingerprint():
                hint = ""
                chunk = old.get("chunk")
                if isinstance(chunk, int) and chunk != self.spec.chunk and chunk >= 1:
                    # the default chunk follows the work since session 7 (it was 512)
                    same = replace(self.spec, chunk=chunk).fingerprint() == old["fingerprint"]
                    if same:
                        hint = (
                            f"; it is this sweep in chunks of {chunk} replicates, not "
                            f"{self.spec.chunk}: set chunk = {chunk} in the sweep file to "
                            "resume it"
                        )
                raise SwarmsimError(
                    f"--out {out}: holds another sweep's results (sweep file "
                    f"{old.get('sweep_file')!r}, fingerprint {old.get('fingerprint')}, this one "
                    f"{self.spec.fingerprint()}){hint or '; name another --out to keep both'}"
                )

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return
        fd = os.open(self.out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise SwarmsimError(
                f"--out {self.out}: another sweep is writing this directory right now"
            ) from None
        self._lock_fd = fd

    def close(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    # ------------------------------------------------------------------ points
    def point_dir(self, index: int) -> Path:
        return self.points_dir / str(index)

    def is_done(self, index: int) -> bool:
        return (self.point_dir(index) / POINT_MARKER).is_file()

    def point_row(self, index: int) -> dict[str, Any]:
        return json.loads((self.point_dir(index) / POINT_MARKER).read_text())

    @contextlib.contextmanager
    def staged_point(self, index: int) -> Iterator[Path]:
        """A staging directory that becomes ``points/<index>/`` when the block succeeds."""
        target = self.point_dir(index)
        stage = Path(tempfile.mkdtemp(prefix=f".{index}.", suffix=".partial", dir=self.points_dir))
        try:
            yield stage
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(stage, 0o777 & ~umask)
        if target.exists():  # an incomplete leftover without its marker: not a result
            shutil.rmtree(target)
        os.replace(stage, target)

    def write_point(
        self,
        point: Point,
        summary: dict[str, Any],
        tables: dict[str, Any],
        metrics: pd.DataFrame,
        row: dict[str, Any],
    ) -> None:
        """Write point ``point``'s directory: ``tables`` (name -> frame or iterable of frames)
        as parquet, its scenario, ``summary.json``, ``metrics.parquet`` and ``point.json``
        (``row``, the marker of a finished point, written last)."""
        import tomli_w

        with self.staged_point(point.index) as stage:
            for name, frame in tables.items():
                write_parquet(frame, stage / f"{name}.parquet")
            header = (
                f"# point {point.index} of the sweep {self.spec.source}: scenario "
                f"{self.spec.scenario_name} with {json.dumps(point.overrides, default=str)}\n"
            )
            write_text(header + tomli_w.dumps(point.table), stage / "scenario.toml")
            write_json(summary, stage / "summary.json")
            write_parquet(metrics, stage / "metrics.parquet")
            write_json(row, stage / POINT_MARKER)

    # ------------------------------------------------------------------ manifest, table
    def write_manifest(self, states: dict[int, dict[str, Any]]) -> None:
        spec = self.spec
        write_json(
            {
                "sweep_file": spec.source,
                "sweep": spec.text,
                "fingerprint": spec.fingerprint(),
                "scenario": spec.scenario_name,
                "model": spec.model,
                "replicates": spec.replicates,
                "seed": spec.seed,
                "steps": spec.steps,
                "reduce": spec.reduce,
                "chunk": spec.chunk,
                "swarmsim_version": _version(),
                "keys": list(spec.keys),
                "points": [
                    {"point": p.index, "overrides": p.overrides, **states[p.index]}
                    for p in spec.points
                ],
            },
            self.out / MANIFEST,
        )

    def write_points_table(self, rows: list[dict[str, Any]]) -> pd.DataFrame:
        """``points.csv`` and ``points.parquet`` from one row per point (in point order)."""
        frame = points_frame(rows, self.spec.keys)
        write_text(frame.to_csv(index=False), self.out / "points.csv")
        write_parquet(frame, self.out / "points.parquet")
        return frame


def points_frame(rows: list[dict[str, Any]], keys: tuple[str, ...]) -> pd.DataFrame:
    """The points table: ``point``, the swept keys, the metric columns, ``state``."""
    frame = pd.DataFrame(rows)
    metric_cols = [c for c in frame.columns if c not in ("point", "state", "error", *keys)]
    cols = ["point", *keys, *metric_cols, "state", *(["error"] if "error" in frame else [])]
    frame = frame.reindex(columns=cols)
    for key in keys:  # a list value (per PP, per route) as text, one cell per point
        if frame[key].map(lambda v: isinstance(v, list | dict)).any():
            frame[key] = frame[key].map(lambda v: json.dumps(v) if not _isnan(v) else v)
    return frame


def _isnan(v: Any) -> bool:
    return isinstance(v, float) and np.isnan(v)
