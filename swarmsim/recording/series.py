"""Per-step series the recording plots: stability measures and route transport."""

from __future__ import annotations

import numpy as np
import pandas as pd

from swarmsim.recording.inputs import RecordingError

__all__ = ["REALIZED_WINDOW", "route_arrays", "spread", "storage", "trailing_mean"]

#: Window (steps) of the trailing mean of ``u_a`` plotted as a route's realized transport:
#: ``E[u_a] = u_c``, so over a window the mean of ``u_a`` tracks the guidance ``u_c`` unless
#: the floor (a small fleet, empty buffers) fails to deliver it.
REALIZED_WINDOW = 10


def spread(levels: np.ndarray) -> np.ndarray:
    """Population standard deviation of the 2N stock levels at each step (units)."""
    return np.asarray(levels, dtype=float).std(axis=1)


def storage(levels: np.ndarray) -> np.ndarray:
    """Storage function ``V = 0.5 * sum_j (x_j - mean(x))^2`` at each step (units squared)."""
    x = np.asarray(levels, dtype=float)
    dev = x - x.mean(axis=1, keepdims=True)
    return 0.5 * np.einsum("ij,ij->i", dev, dev)


def trailing_mean(values: np.ndarray, window: int = REALIZED_WINDOW) -> np.ndarray:
    """Mean of the last ``min(window, t+1)`` rows at each row ``t`` (axis 0)."""
    v = np.asarray(values, dtype=float)
    csum = np.cumsum(np.concatenate([np.zeros((1, *v.shape[1:])), v]), axis=0)
    t = np.arange(1, v.shape[0] + 1)
    lo = np.maximum(t - window, 0)
    n = (t - lo).reshape(-1, *([1] * (v.ndim - 1)))
    return (csum[t] - csum[lo]) / n


def route_arrays(frame: pd.DataFrame, steps: int, n_routes: int) -> tuple[np.ndarray, np.ndarray]:
    """``u_c`` and ``u_a`` as ``(T, M)`` arrays from a ``routes.parquet`` frame.

    Steps run 0..T-1 and routes 1..M; a (step, route) the frame lacks is NaN (a gap in the plot).
    """
    step = frame["step"].to_numpy(dtype=np.int64)
    route = frame["route"].to_numpy(dtype=np.int64)
    for key, vals, hi in (("step", step, steps - 1), ("route", route, n_routes)):
        lo = 0 if key == "step" else 1
        bad = (vals < lo) | (vals > hi)
        if bad.any():
            raise RecordingError("routes", key, int(vals[bad][0]), f"an integer in {lo}..{hi}")
    if pd.MultiIndex.from_arrays([step, route]).has_duplicates:
        raise RecordingError(
            "routes", "(step, route)", "duplicate rows", "one row per step and route"
        )
    u_c = np.full((steps, n_routes), np.nan)
    u_a = np.full((steps, n_routes), np.nan)
    u_c[step, route - 1] = frame["u_c"].to_numpy(dtype=float)
    u_a[step, route - 1] = frame["u_a"].to_numpy(dtype=float)
    return u_c, u_a
