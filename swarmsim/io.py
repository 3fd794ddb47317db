"""Atomic output: nothing half-written is ever left in a results directory.

Each writer writes to a temporary file in the target's directory and then renames it over
the target with ``os.replace`` (atomic on POSIX). If writing fails the temporary file is
removed and any earlier file of that name is untouched.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "atomic_path",
    "remove_temporaries",
    "write_bytes",
    "write_json",
    "write_parquet",
    "write_text",
]


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it replaces ``target``."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix or target.suffix + ".tmp", dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates the file 0600; results get the permissions of any other new file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def remove_temporaries(directory: str | os.PathLike) -> None:
    """Remove the temporary files of :func:`atomic_path` in ``directory`` (``.<name>.*.tmp``).

    A writer killed by SIGKILL (no ``finally`` runs) leaves its temporary file behind. Call
    this only on a directory no one else is writing into (one whose lock this process holds).
    """
    for tmp in Path(directory).glob(".*.tmp"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)


def _write(
    target: str | os.PathLike, writer: Callable[[Path], None], suffix: str | None = None
) -> Path:
    with atomic_path(target, suffix) as tmp:
        writer(tmp)
    return Path(target)


def write_parquet(frame: pd.DataFrame | Iterable[pd.DataFrame], target: str | os.PathLike) -> Path:
    """Write ``frame`` to ``target`` as parquet (pyarrow), atomically.

    ``frame`` may also be an iterable of frames with the same columns and dtypes (e.g. one
    per block of replicates): each becomes a row group, and only one is in memory at a time.
    """
    import pandas as pd  # here, not at the top: a command imports this module before its work

    if isinstance(frame, pd.DataFrame):
        return _write(target, lambda p: frame.to_parquet(p, index=False, engine="pyarrow"))
    return _write(target, lambda p: _write_batches(frame, p))


def _write_batches(frames: Iterable[pd.DataFrame], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    writer = None
    try:
        for frame in frames:
            table = pa.Table.from_pandas(frame, preserve_index=False)
            if writer is None:
                writer = pq.ParquetWriter(path, table.schema)
            writer.write_table(table)
    finally:
        if writer is not None:
            writer.close()
    if writer is None:
        raise ValueError(f"{path}: no frames to write")


def write_json(obj: Any, target: str | os.PathLike) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return _write(
        target, lambda p: p.write_text(json.dumps(obj, indent=2, default=_json_default) + "\n")
    )


def write_text(text: str, target: str | os.PathLike) -> Path:
    return _write(target, lambda p: p.write_text(text))


def write_bytes(data: bytes, target: str | os.PathLike) -> Path:
    return _write(target, lambda p: p.write_bytes(data))


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serializable: {type(obj).__name__}")
