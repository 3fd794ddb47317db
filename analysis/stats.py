"""Ensemble statistics: means with confidence intervals and two-sample distances.

Every estimate the analysis layer reports over replicates is a :class:`Estimate` (mean,
95% confidence interval from Student's t, the number of replicates used and the number
that had no value, e.g. a run that never settled), never a bare number.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy import stats

__all__ = ["CONFIDENCE", "Estimate", "ci_separated", "mean_ci", "standardized_mean_difference"]

#: Confidence level of every interval the analysis layer reports.
CONFIDENCE = 0.95


@lru_cache(maxsize=256)
def _t_quantile(q: float, df: int) -> float:
    """Student's t quantile (cached: the claims re-level many estimates at a few levels)."""
    return float(stats.t.ppf(q, df))


@dataclass(frozen=True)
class Estimate:
    """Ensemble mean of one quantity with its confidence interval.

    ``low``/``high`` bound the mean at level ``confidence`` (t interval; NaN when fewer than
    two finite values). ``n`` counts finite values, ``missing`` the NaN ones.
    """

    mean: float
    low: float
    high: float
    n: int
    missing: int = 0
    confidence: float = CONFIDENCE

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0

    def to_dict(self) -> dict:
        return asdict(self)

    def at_level(self, confidence: float) -> Estimate:
        """The same estimate with its t interval at another ``confidence`` (the standard error
        is recovered from this interval's half-width)."""
        if not (0.0 < confidence < 1.0):
            raise ValueError(f"confidence = {confidence}: must lie in (0, 1)")
        if self.n < 2 or not np.isfinite(self.half_width):
            return Estimate(self.mean, self.low, self.high, self.n, self.missing, confidence)
        df = self.n - 1
        sem = self.half_width / _t_quantile(0.5 + self.confidence / 2.0, df)
        h = sem * _t_quantile(0.5 + confidence / 2.0, df)
        return Estimate(self.mean, self.mean - h, self.mean + h, self.n, self.missing, confidence)

    def __str__(self) -> str:
        if not np.isfinite(self.mean):
            return f"n/a ({self.missing} of {self.n + self.missing} missing)"
        if not np.isfinite(self.low):  # one value: no interval
            return f"{self.mean:.4g} (one value, no interval; {self.missing} missing)"
        s = f"{self.mean:.4g} [{self.low:.4g}, {self.high:.4g}]"
        return s + (f" ({self.missing} missing)" if self.missing else "")


def mean_ci(values: np.ndarray, confidence: float = CONFIDENCE) -> Estimate:
    """Mean of the finite entries of ``values`` with a t confidence interval."""
    v = np.asarray(values, dtype=float).ravel()
    finite = v[np.isfinite(v)]
    n, missing = int(finite.size), int(v.size - finite.size)
    if n == 0:
        return Estimate(float("nan"), float("nan"), float("nan"), 0, missing, confidence)
    mean = float(finite.mean())
    if n < 2:
        return Estimate(mean, float("nan"), float("nan"), n, missing, confidence)
    sem = float(finite.std(ddof=1) / np.sqrt(n))
    if sem == 0.0:
        return Estimate(mean, mean, mean, n, missing, confidence)
    low, high = stats.t.interval(confidence, n - 1, loc=mean, scale=sem)
    return Estimate(mean, float(low), float(high), n, missing, confidence)


def ci_separated(a: Estimate, b: Estimate) -> int:
    """``-1`` when ``a``'s interval lies wholly below ``b``'s, ``+1`` above, ``0`` when they overlap
    (or either is undefined)."""
    if not all(np.isfinite([a.low, a.high, b.low, b.high])):
        return 0
    if a.high < b.low:
        return -1
    if a.low > b.high:
        return 1
    return 0


def standardized_mean_difference(a: np.ndarray, b: np.ndarray, axis: int = 0) -> np.ndarray:
    """``(mean(a) - mean(b)) / pooled sd`` along ``axis`` (Cohen's d; 0 where both samples are
    constant and equal, inf where they are constant and differ)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    na, nb = a.shape[axis], b.shape[axis]
    va = a.var(axis=axis, ddof=1) if na > 1 else np.zeros_like(a.mean(axis=axis))
    vb = b.var(axis=axis, ddof=1) if nb > 1 else np.zeros_like(b.mean(axis=axis))
    pooled = np.sqrt(((na - 1) * va + (nb - 1) * vb) / max(na + nb - 2, 1))
    diff = a.mean(axis=axis) - b.mean(axis=axis)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(
            pooled > 0, diff / np.where(pooled > 0, pooled, 1.0), np.where(diff == 0, 0.0, np.inf)
        )
    return d
