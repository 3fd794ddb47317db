"""Compiled per-replicate metrics (numba, ``nogil``): the one computation behind
:mod:`swarmsim.metrics`.

:func:`block_metrics` makes one pass over each replicate's levels ``(T+1, 2N)`` per block and
writes every per-replicate metric into the caller's output row; the public functions of
:mod:`swarmsim.metrics` (``spread``, ``fluctuation``, ...) call the same row helpers, so a
metric of :func:`swarmsim.metrics.run_metrics` is bit for bit the public function's value.

Sums over the 2N buffers of one step are taken in four interleaved partial sums
(``(a0 + a1) + (a2 + a3)``, then the tail): a fixed order, so the result does not depend on the
caller, and four independent additions per cycle instead of one chain of 2N. Sums over steps
(window means) are sequential. Nothing here keeps state between calls: blocks may be computed
on several threads at once, each writing its own output rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "BASE_COLUMNS",
    "balance_rows",
    "block_metrics",
    "distance_rows",
    "fluctuation_rows",
    "negative_rows",
    "spread_rows",
    "stay_below_rows",
]

#: Output columns of :func:`block_metrics` before the ``K`` recovery columns (then, when the
#: mass balance is computed, one last column ``mass_balance_error``).
BASE_COLUMNS = 6


@njit(cache=True, nogil=True)
def _step_sum(lv, t):  # pragma: no cover - compiled
    """Sum of ``lv[t, :]`` in the fixed order of the module docstring."""
    n = lv.shape[1]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    i = 0
    while i + 4 <= n:
        a0 += lv[t, i]
        a1 += lv[t, i + 1]
        a2 += lv[t, i + 2]
        a3 += lv[t, i + 3]
        i += 4
    acc = (a0 + a1) + (a2 + a3)
    while i < n:
        acc += lv[t, i]
        i += 1
    return acc


@njit(cache=True, nogil=True)
def _step_sqdev(lv, t, c):  # pragma: no cover - compiled
    """Sum of ``(lv[t, :] - c)^2``, in the order of :func:`_step_sum`."""
    n = lv.shape[1]
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    i = 0
    while i + 4 <= n:
        d0 = lv[t, i] - c
        d1 = lv[t, i + 1] - c
        d2 = lv[t, i + 2] - c
        d3 = lv[t, i + 3] - c
        a0 += d0 * d0
        a1 += d1 * d1
        a2 += d2 * d2
        a3 += d3 * d3
        i += 4
    acc = (a0 + a1) + (a2 + a3)
    while i < n:
        d = lv[t, i] - c
        acc += d * d
        i += 1
    return acc


@njit(cache=True, nogil=True)
def _spread_series(lv, total, s):  # pragma: no cover - compiled
    """``s[t]``: population standard deviation of the 2N levels ``lv[t, :]`` (two passes, as
    ``numpy.std``: ``sqrt(sum (x - mean)^2 / 2N)``); ``total[t]``: their sum.

    One loop per stage over the steps rather than one per step: the stages of one step
    depend on each other (sum, divide, sum of squares, divide, root), those of different
    steps do not, and separate loops let the processor overlap them. The sums go two steps
    at a time (steps ``t`` and ``t + 1`` in the ``a`` and ``b`` chains, written out: eight
    independent chains of additions instead of four, twice as fast again); each step's
    sums are those of :func:`_step_sum` and :func:`_step_sqdev`, in the same order."""
    n = lv.shape[1]
    t1 = lv.shape[0]
    g = n // 4
    t = 0
    while t + 2 <= t1:
        p = lv[t]
        q = lv[t + 1]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        b3 = 0.0
        for k in range(g):
            a0 += p[4 * k]
            a1 += p[4 * k + 1]
            a2 += p[4 * k + 2]
            a3 += p[4 * k + 3]
            b0 += q[4 * k]
            b1 += q[4 * k + 1]
            b2 += q[4 * k + 2]
            b3 += q[4 * k + 3]
        x = (a0 + a1) + (a2 + a3)
        y = (b0 + b1) + (b2 + b3)
        for i in range(4 * g, n):
            x += p[i]
            y += q[i]
        total[t] = x
        total[t + 1] = y
        t += 2
    if t < t1:
        total[t] = _step_sum(lv, t)
    for t in range(t1):
        s[t] = total[t] / n
    t = 0
    while t + 2 <= t1:
        p = lv[t]
        q = lv[t + 1]
        cp = s[t]
        cq = s[t + 1]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        b3 = 0.0
        for k in range(g):
            d0 = p[4 * k] - cp
            d1 = p[4 * k + 1] - cp
            d2 = p[4 * k + 2] - cp
            d3 = p[4 * k + 3] - cp
            e0 = q[4 * k] - cq
            e1 = q[4 * k + 1] - cq
            e2 = q[4 * k + 2] - cq
            e3 = q[4 * k + 3] - cq
            a0 += d0 * d0
            a1 += d1 * d1
            a2 += d2 * d2
            a3 += d3 * d3
            b0 += e0 * e0
            b1 += e1 * e1
            b2 += e2 * e2
            b3 += e3 * e3
        x = (a0 + a1) + (a2 + a3)
        y = (b0 + b1) + (b2 + b3)
        for i in range(4 * g, n):
            d = p[i] - cp
            x += d * d
            e = q[i] - cq
            y += e * e
        s[t] = x
        s[t + 1] = y
        t += 2
    if t < t1:
        s[t] = _step_sqdev(lv, t, s[t])
    for t in range(t1):
        s[t] = math.sqrt(s[t] / n)


@njit(cache=True, nogil=True)
def _distance(lv, t, c):  # pragma: no cover - compiled
    """Root-mean-square distance of the 2N levels at step ``t`` from the value ``c``."""
    return math.sqrt(_step_sqdev(lv, t, c) / lv.shape[1])


@njit(cache=True, nogil=True)
def _fluctuation(lv, lo, hi, mean, m2):  # pragma: no cover - compiled
    """Mean over the buffers of each buffer's temporal standard deviation (population, two
    passes) over steps ``lo .. hi`` inclusive. ``mean``, ``m2``: ``(2N,)`` scratch."""
    n = lv.shape[1]
    w = hi - lo + 1
    for j in range(n):
        mean[j] = 0.0
        m2[j] = 0.0
    for t in range(lo, hi + 1):
        for j in range(n):
            mean[j] += lv[t, j]
    for j in range(n):
        mean[j] /= w
    for t in range(lo, hi + 1):
        for j in range(n):
            d = lv[t, j] - mean[j]
            m2[j] += d * d
    acc = 0.0
    for j in range(n):
        acc += math.sqrt(m2[j] / w)
    return acc / n


@njit(cache=True, nogil=True)
def _stay_below(s, start, end, tol):  # pragma: no cover - compiled
    """The first step ``t`` in ``[start, end)`` with ``s[t:end] <= tol`` throughout (NaN
    counts as above ``tol``); NaN when there is none (the last value is above, or the range
    is empty)."""
    t = end - 1
    while t >= start and s[t] <= tol:
        t -= 1
    first = t + 1
    if first < end:
        return float(first)
    return np.nan


@njit(cache=True, nogil=True)
def _any_negative(lv):  # pragma: no cover - compiled
    """Whether any value of ``lv`` is below 0 (NaN is not), in one flat pass that
    vectorizes (the count of negative steps, a short loop per step, takes 2-3 times as
    long, and most replicates have no negative level at all)."""
    flat = lv.ravel()  # a view of a C-contiguous array (a copy otherwise)
    count = 0
    for i in range(flat.size):
        count += flat[i] < 0.0
    return count > 0


@njit(cache=True, nogil=True)
def block_metrics(
    levels, transit, expected, consensus, initial_mean, lo, hi, ds, tol, out
):  # pragma: no cover - compiled
    """Every per-replicate metric of a block of replicates, into ``out`` ``(b, C)``.

    ``levels`` ``(b, T+1, 2N)``; ``transit`` ``(b, T+1)`` material in transit and
    ``expected`` ``(T+1,)`` the expected total (initial + flows + disturbances), or both of
    shape ``(0, 0)`` / ``(0,)``: then no mass-balance column. ``consensus``: the consensus
    value at the last step (used when ``initial_mean`` is false; else each replicate's mean
    level at step 0). ``lo .. hi``: the fluctuation window, inclusive, ``0 <= lo <= hi <= T``.
    ``ds``: sorted disturbance steps in ``(0, T]`` (int64). ``tol``: settling tolerance.

    Columns of ``out``: spread at the last step, mean spread over the window, distance to
    consensus at the last step, fluctuation, settling step (first step from which the spread
    stays <= tol until the first disturbance or the end; NaN: never), steps with a negative
    level, then per disturbance the steps after it until the spread stays <= tol until the
    next one (or the end; NaN: never), then (with ``transit``) the largest
    ``|buffers + transit - expected|`` over the steps (NaN if any step's is NaN).
    """
    b = levels.shape[0]
    t1 = levels.shape[1]
    n = levels.shape[2]
    k = ds.shape[0]
    balance = transit.shape[0] > 0
    s = np.empty(t1)
    total = np.empty(t1)
    mean = np.empty(n)
    m2 = np.empty(n)
    until = ds[0] if k > 0 else t1
    base = BASE_COLUMNS
    for r in range(b):
        lv = levels[r]
        _spread_series(lv, total, s)
        negative = 0
        if _any_negative(lv):  # (rare: the steps are counted only then)
            for t in range(t1):
                below = False
                for j in range(n):
                    below |= lv[t, j] < 0.0
                negative += below
        if balance:
            err = 0.0
            for t in range(t1):
                e = abs((total[t] + transit[r, t]) - expected[t])
                if not e <= err and not math.isnan(err):
                    err = e  # a NaN step makes the maximum NaN, as numpy's max
            out[r, base + k] = err
        acc = 0.0
        for t in range(lo, hi + 1):
            acc += s[t]
        c = _step_sum(lv, 0) / n if initial_mean else consensus
        out[r, 0] = s[t1 - 1]
        out[r, 1] = acc / (hi - lo + 1)
        out[r, 2] = _distance(lv, t1 - 1, c)
        out[r, 3] = _fluctuation(lv, lo, hi, mean, m2)
        out[r, 4] = _stay_below(s, 0, until, tol)
        out[r, 5] = float(negative)
        for q in range(k):
            end = ds[q + 1] if q + 1 < k else t1
            out[r, base + q] = _stay_below(s, ds[q], end, tol) - ds[q]


@njit(cache=True, nogil=True)
def spread_rows(levels, out):  # pragma: no cover - compiled
    """``out[r, t]``: the spread of replicate ``r`` at step ``t``."""
    total = np.empty(levels.shape[1])
    for r in range(levels.shape[0]):
        _spread_series(levels[r], total, out[r])


@njit(cache=True, nogil=True)
def distance_rows(levels, consensus, initial_mean, out):  # pragma: no cover - compiled
    """``out[r, t]``: RMS distance of replicate ``r``'s levels at step ``t`` from
    ``consensus[t]`` (or, with ``initial_mean``, from its mean level at step 0)."""
    n = levels.shape[2]
    for r in range(levels.shape[0]):
        lv = levels[r]
        c0 = _step_sum(lv, 0) / n
        for t in range(levels.shape[1]):
            out[r, t] = _distance(lv, t, c0 if initial_mean else consensus[t])


@njit(cache=True, nogil=True)
def fluctuation_rows(levels, lo, hi, out):  # pragma: no cover - compiled
    """``out[r]``: the fluctuation of replicate ``r`` over steps ``lo .. hi`` inclusive."""
    n = levels.shape[2]
    mean = np.empty(n)
    m2 = np.empty(n)
    for r in range(levels.shape[0]):
        out[r] = _fluctuation(levels[r], lo, hi, mean, m2)


@njit(cache=True, nogil=True)
def stay_below_rows(s, start, end, tol, out):  # pragma: no cover - compiled
    """``out[r]``: :func:`_stay_below` of row ``r`` of ``s`` over ``[start, end)``."""
    for r in range(s.shape[0]):
        out[r] = _stay_below(s[r], start, end, tol)


@njit(cache=True, nogil=True)
def negative_rows(levels, out):  # pragma: no cover - compiled
    """``out[r]``: steps of replicate ``r`` with at least one negative level."""
    for r in range(levels.shape[0]):
        negative = 0
        for t in range(levels.shape[1]):
            below = False
            for j in range(levels.shape[2]):
                below |= levels[r, t, j] < 0.0
            negative += below
        out[r] = negative


@njit(cache=True, nogil=True)
def balance_rows(levels, transit, expected, out):  # pragma: no cover - compiled
    """``out[r, t]``: buffers + ``transit[r, t]`` - ``expected[t]`` (the signed mass-balance
    error, units of material); ``transit`` of shape ``(0, 0)``: none in transit."""
    with_transit = transit.shape[0] > 0
    for r in range(levels.shape[0]):
        lv = levels[r]
        for t in range(levels.shape[1]):
            total = _step_sum(lv, t)
            if with_transit:
                total = total + transit[r, t]
            out[r, t] = total - expected[t]
