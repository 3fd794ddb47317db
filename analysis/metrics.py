"""Metrics of stock-level trajectories, from any run (aggregate or vehicle level).

The per-replicate metrics are the simulator's (:mod:`swarmsim.metrics`, their one definition,
re-exported here under the same names); this module adds the ensemble table.

Input is either a tidy trajectories frame (columns ``replicate``, ``step``, ``pp`` 1-based,
``buffer`` "input"|"output", ``level``; docs/architecture.md) or an array of levels of shape
``(R, T+1, 2N)`` in the stacked order ``[x_I^1, x_O^1, x_I^2, ...]``. Every metric is computed
per replicate; :func:`ensemble_table` turns per-replicate values into ensemble means with 95%
confidence intervals, and the times to settle or recover (which some replicates never reach)
into the fraction that reached them and a Kaplan-Meier median. Levels are in units of material,
time in control steps.

Pass the scenario to :func:`run_metrics`: the settling step is counted up to the first
disturbance and the recovery after it, and the consensus value follows the scenario's flows
and disturbances. Without it a disturbance is invisible, and a run that settled, was disturbed
and recovered counts as settling late.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from swarmsim.analysis.stats import Estimate, mean_ci, time_to_event
from swarmsim.metrics import (
    FLUCTUATION_WINDOW,
    METRICS,
    SETTLE_TOL,
    TIME_METRICS,
    as_levels,
    consensus_value,
    distance_to_consensus,
    fluctuation,
    levels_from_frame,
    mass_balance_error,
    negative_stock_steps,
    recovery_steps,
    run_metrics,
    scenario_consensus,
    settling_step,
    spread,
)

__all__ = [
    "FLUCTUATION_WINDOW",
    "METRICS",
    "SETTLE_TOL",
    "TIME_METRICS",
    "as_levels",
    "consensus_value",
    "distance_to_consensus",
    "ensemble_table",
    "fluctuation",
    "levels_from_frame",
    "mass_balance_error",
    "negative_stock_steps",
    "recovery_steps",
    "run_metrics",
    "scenario_consensus",
    "settling_step",
    "spread",
]


def _is_time_metric(column: str) -> bool:
    return any(column == m or (m.endswith("_") and column.startswith(m)) for m in TIME_METRICS)


def ensemble_table(
    per_replicate: pd.DataFrame,
    confidence: float = 0.95,
    horizons: dict[str, float] | None = None,
) -> pd.DataFrame:
    """Ensemble estimate of every metric column of ``per_replicate``.

    Returns one row per metric: ``metric``, ``mean``, ``ci_low``, ``ci_high``, ``n``,
    ``missing``, and for the times to settle / recover also ``settled_fraction``, ``median``,
    ``median_ci_low``, ``median_ci_high`` (Kaplan-Meier, right-censored at the window end of
    ``horizons``, default ``per_replicate.attrs["horizons"]``). The mean of a time is given
    only when every replicate settled (NaN otherwise: a mean over the replicates that settled
    would hide the ones that did not).
    """
    horizons = {**per_replicate.attrs.get("horizons", {}), **(horizons or {})}
    rows = []
    for col in per_replicate.columns:
        if col == "replicate":
            continue
        values = per_replicate[col].to_numpy(dtype=float)
        est: Estimate = mean_ci(values, confidence)
        row = {
            "metric": col,
            "mean": est.mean,
            "ci_low": est.low,
            "ci_high": est.high,
            "n": est.n,
            "missing": est.missing,
        }
        if _is_time_metric(col):
            finite = values[np.isfinite(values)]
            horizon = horizons.get(col, float(finite.max()) + 1 if finite.size else 0.0)
            tte = time_to_event(values, horizon, confidence)
            if tte.missing:
                row.update(mean=np.nan, ci_low=np.nan, ci_high=np.nan)
            row.update(
                settled_fraction=tte.fraction,
                median=tte.median,
                median_ci_low=tte.low,
                median_ci_high=tte.high,
            )
        rows.append(row)
    return pd.DataFrame(rows)
