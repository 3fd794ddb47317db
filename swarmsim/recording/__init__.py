"""rerun recordings of swarmsim runs: the factory, the moving swarm, stocks and events.

``record_run`` records one replicate from arrays and frames; ``record_directory`` records
from a results directory (``swarmsim rerun``, and ``swarmsim run --rerun`` from memory).

Both are loaded on first use (PEP 562): they import rerun, which takes about half a second,
and ``import swarmsim`` or a ``swarmsim run`` without ``--rerun`` must not pay for it.
"""

from __future__ import annotations

import importlib
from typing import Any

from swarmsim.recording.inputs import RecordingError

__all__ = ["RecordingError", "record_directory", "record_run"]

_HOMES = {
    "record_directory": "swarmsim.recording.directory",
    "record_run": "swarmsim.recording.record",
}


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
        globals()[name] = value  # once loaded, an ordinary module attribute
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
