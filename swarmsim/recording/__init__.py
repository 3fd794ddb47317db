"""rerun recordings of swarmsim runs: the factory, the moving swarm, stocks and events.

``record_run`` records one replicate from arrays and frames (what ``swarmsim run --rerun``
uses); ``record_directory`` records from a results directory (``swarmsim rerun``).

The names are loaded on first use (PEP 562): importing rerun takes about half a second,
which ``import swarmsim`` and a ``swarmsim run`` without ``--rerun`` must not pay.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = ["RecordingError", "record_directory", "record_run"]

_HOMES = {
    "RecordingError": "swarmsim.recording.inputs",
    "record_directory": "swarmsim.recording.directory",
    "record_run": "swarmsim.recording.record",
}

if TYPE_CHECKING:
    from swarmsim.recording.directory import record_directory
    from swarmsim.recording.inputs import RecordingError
    from swarmsim.recording.record import record_run


def __getattr__(name: str) -> Any:
    if name in _HOMES:
        value = getattr(importlib.import_module(_HOMES[name]), name)
        globals()[name] = value  # once loaded, an ordinary module attribute
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
