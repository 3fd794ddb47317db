"""Discrete events of a run as text-log rows: disturbances, breakdowns, lost dispatches."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import pandas as pd

from swarmsim.recording.inputs import EVENT_KINDS, RecordingError

__all__ = ["EVENT_LEVELS", "disturbance_events", "event_rows", "lost_dispatch_events"]

#: Text-log level of each event kind.
EVENT_LEVELS = {
    "disturbance": "WARN",
    "breakdown": "ERROR",
    "repair": "INFO",
    "lost_dispatch": "WARN",
}


def disturbance_events(disturbances: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """An events frame from scenario ``[[disturbances]]`` tables (``step``, ``pp`` 1-based,
    ``buffer``, ``amount``), e.g. when a run wrote no ``events.parquet``."""
    rows = [
        {
            "time": float(d["step"]),
            "kind": "disturbance",
            "text": f"disturbance: {float(d['amount']):+g} units at PP {d['pp']} {d['buffer']} buffer",
        }
        for d in disturbances
    ]
    return pd.DataFrame(rows, columns=["time", "kind", "text"])


def lost_dispatch_events(trips: pd.DataFrame) -> pd.DataFrame:
    """An events frame with one row per lost dispatch in ``trips.parquet``."""
    lost = trips[trips["kind"].astype(str) == "lost"]
    text = [
        f"lost dispatch: route {int(r)} ({int(o)} -> {int(d)}), vehicle {v}"
        for r, o, d, v in zip(
            lost["route"], lost["origin"], lost["destination"], lost["vehicle"], strict=True
        )
    ]
    return pd.DataFrame(
        {"time": lost["depart"].to_numpy(dtype=float), "kind": "lost_dispatch", "text": text}
    )


def event_rows(
    frame: pd.DataFrame, steps: int
) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """``(time, step, text, level)`` of the events inside the run, sorted by time.

    ``time`` is in control steps; ``step`` is ``ceil(time)``, the tick convention of
    :func:`swarmsim.recording.motion.tick_steps`. Events outside ``0..steps`` are an error.
    """
    kinds = frame["kind"].astype(str)
    unknown = ~kinds.isin(EVENT_KINDS)
    if unknown.any():
        raise RecordingError(
            "events", "kind", kinds[unknown].iloc[0], f"one of {', '.join(EVENT_KINDS)}"
        )
    f = frame.assign(kind=kinds).sort_values("time", kind="stable")
    time = f["time"].to_numpy(dtype=float)
    bad = ~np.isfinite(time) | (time < 0) | (time > steps)
    if bad.any():
        raise RecordingError("events", "time", float(time[bad][0]), f"a time in 0..{steps} steps")
    step = np.ceil(time - 1e-9).astype(np.int64)
    text = [f"[{k}] {t}" for k, t in zip(f["kind"], f["text"].astype(str), strict=True)]
    level = [EVENT_LEVELS[k] for k in f["kind"]]
    return time, step, text, level
