"""Per-replicate metrics of a chunk of a point, and a point's ensemble row with 95% CIs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from swarmsim.scenario.model import Scenario

__all__ = ["ensemble_row", "replicate_metrics"]


def replicate_metrics(
    scenario: Scenario, levels: np.ndarray, balance_error: np.ndarray, first: int
) -> pd.DataFrame:
    """One row per replicate: the metrics of ``swarmsim.analysis.metrics.run_metrics``
    (spread, distance to consensus, fluctuation, settling, negative steps, recovery after each
    disturbance; units of material or steps) and ``mass_balance_error`` (largest
    ``|buffers + in transit - expected|``, units of material).

    ``levels`` ``(R, T+1, 2N)`` and ``balance_error`` ``(R, T+1)`` of the replicates
    ``first .. first + R - 1``; the ``replicate`` column holds those ensemble indices.
    """
    from swarmsim.analysis import metrics as mt

    cons = mt.consensus_value(
        scenario.factory.x0,
        levels.shape[1] - 1,
        scenario.flow_vector(),
        scenario.disturbance_table(),
    )
    ds = sorted({d.step for d in scenario.disturbances})
    frame = mt.run_metrics(levels, disturbance_steps=ds, consensus=cons)
    frame["replicate"] = np.arange(first, first + levels.shape[0])
    frame["mass_balance_error"] = np.abs(balance_error).max(axis=1)
    return frame


def ensemble_row(per_replicate: pd.DataFrame) -> dict[str, Any]:
    """``{metric}_mean``, ``{metric}_ci_low``, ``{metric}_ci_high`` (95% t interval over the
    replicates with a value) for every metric column, in column order."""
    from swarmsim.analysis.stats import mean_ci

    row: dict[str, Any] = {}
    for col in per_replicate.columns:
        if col == "replicate":
            continue
        est = mean_ci(per_replicate[col].to_numpy(dtype=float))
        row[f"{col}_mean"] = est.mean
        row[f"{col}_ci_low"] = est.low
        row[f"{col}_ci_high"] = est.high
    return row
