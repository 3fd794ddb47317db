"""Per-replicate metrics of a chunk of a point, and a point's ensemble row with 95% CIs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from swarmsim.estimates import mean_ci, time_to_event
from swarmsim.metrics import MetricSpec
from swarmsim.scenario.model import Scenario

__all__ = ["ensemble_row", "replicate_metrics"]


def replicate_metrics(
    scenario: Scenario, levels: np.ndarray, balance_error: np.ndarray, first: int
) -> pd.DataFrame:
    """One row per replicate: the metrics of :func:`swarmsim.metrics.run_metrics` (spread,
    distance to consensus, fluctuation, settling, negative steps, recovery after each
    disturbance; units of material or steps) and ``mass_balance_error`` (largest
    ``|buffers + in transit - expected|``, units of material).

    ``levels`` ``(R, T+1, 2N)`` and ``balance_error`` ``(R, T+1)`` (signed, e.g.
    ``AggregateResult.mass_balance_error()`` or a vehicle run's ledger error) of the replicates
    ``first .. first + R - 1``; the ``replicate`` column holds those ensemble indices. A
    streaming run that holds blocks of levels and transit instead computes the same table with
    :class:`swarmsim.metrics.MetricSpec` (``for_scenario``, ``compute`` per block, ``frame``).
    """
    lv = np.asarray(levels, dtype=float)
    spec = MetricSpec.for_scenario(scenario, lv.shape[1] - 1, mass_balance=False)
    values = spec.empty(lv.shape[0])
    spec.compute(lv, None, values)
    frame = spec.frame(values, first)
    frame["mass_balance_error"] = np.abs(np.asarray(balance_error, dtype=float)).max(axis=1)
    return frame


def ensemble_row(per_replicate: pd.DataFrame) -> dict[str, Any]:
    """One point's row of ``points.csv``: for every metric column, in column order,
    ``{metric}_mean``, ``{metric}_ci_low``, ``{metric}_ci_high`` (95% t interval over the
    replicates with a value).

    A time to an event (``settling_step``, ``recovery_<step>``: the columns named in
    ``per_replicate.attrs["horizons"]``, which :func:`replicate_metrics` sets, with the step
    each one's window ends) is right-censored where a replicate did not get there. Its mean
    and interval are given only when every replicate got there (NaN otherwise: a mean over
    the replicates that did would drop the others silently), followed by
    ``{metric}_settled_fraction`` (the fraction that got there) and the Kaplan-Meier median
    ``{metric}_median`` with its 95% interval ``{metric}_median_ci_low`` /
    ``{metric}_median_ci_high`` (:func:`swarmsim.estimates.time_to_event`): the median is NaN
    when more than half never got there ("not settled"), the upper end inf when the interval
    reaches past the window, steps.
    """
    horizons = per_replicate.attrs.get("horizons")
    if horizons is None and "settling_step" in per_replicate.columns:
        raise ValueError(
            "per-replicate metrics without attrs['horizons']: the times to settle and recover "
            "cannot be told from censored ones (use replicate_metrics)"
        )
    horizons = horizons or {}
    row: dict[str, Any] = {}
    for col in per_replicate.columns:
        if col == "replicate":
            continue
        values = per_replicate[col].to_numpy(dtype=float)
        times = col in horizons
        est = mean_ci(values)
        censored = times and bool(np.isnan(values).any())
        row[f"{col}_mean"] = float("nan") if censored else est.mean
        row[f"{col}_ci_low"] = float("nan") if censored else est.low
        row[f"{col}_ci_high"] = float("nan") if censored else est.high
        if times:
            km = time_to_event(values, horizons[col])
            row[f"{col}_settled_fraction"] = km.fraction
            row[f"{col}_median"] = km.median
            row[f"{col}_median_ci_low"] = km.low
            row[f"{col}_median_ci_high"] = km.high
    return row
