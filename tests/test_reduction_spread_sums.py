"""The per-replicate metrics' sums over a step's 2N levels are taken in one fixed order
(swarmsim/metrics_kernel.py: four interleaved partial sums from 0.0, ``(a0 + a1) + (a2 +
a3)``, then the tail), whatever the kernel's loop structure (it computes two steps side by
side, one alone when the count of steps is odd). Checked bit for bit against that order
written out here in plain Python, on shapes that exercise every branch, with magnitudes
spread so that another order of the same additions gives other bits (shown below)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmsim import metrics_kernel as mk


def _ordered_sum(values) -> float:
    """The documented order: partial sums a_q over values q, q + 4, ... (from 0.0), then
    ``(a0 + a1) + (a2 + a3)``, then the values past the last group of four, in turn."""
    n = len(values)
    g = n // 4
    a = [0.0, 0.0, 0.0, 0.0]
    for k in range(g):
        for q in range(4):
            a[q] += values[4 * k + q]
    acc = (a[0] + a[1]) + (a[2] + a[3])
    for i in range(4 * g, n):
        acc += values[i]
    return acc


def _reference(lv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per step of ``lv`` ``(T+1, 2N)``: the total and the population std (two passes)."""
    n = lv.shape[1]
    total = np.array([_ordered_sum([float(v) for v in row]) for row in lv])
    spread = np.empty(lv.shape[0])
    for t, row in enumerate(lv):
        mean = total[t] / n
        spread[t] = math.sqrt(_ordered_sum([(float(v) - mean) ** 2 for v in row]) / n)
    return total, spread


def _levels(seed: int, t1: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 1.0, (t1, n)) * 10.0 ** rng.integers(-6, 7, (t1, n))


@pytest.mark.parametrize("t1", [1, 2, 3, 8, 61])
@pytest.mark.parametrize("n", [1, 3, 4, 6, 12, 13])
def test_spread_and_totals_follow_the_documented_order_bit_for_bit(t1, n):
    lv = _levels(t1 * 100 + n, t1, n)
    total, spread = _reference(lv)
    got = np.empty((1, t1))
    mk.spread_rows(lv[None], got)
    assert got[0].tobytes() == spread.tobytes()
    # the totals, through the mass-balance column (|total + 0 - expected| with expected 0)
    out = np.empty((1, mk.BASE_COLUMNS + 1))
    mk.block_metrics(
        lv[None], np.zeros((1, t1)), np.zeros(t1), 0.0, False, 0, t1 - 1,
        np.zeros(0, np.int64), 1.0, out,
    )  # fmt: skip
    assert out[0, -1] == np.abs(total).max()


def test_another_order_of_the_same_additions_gives_other_bits():
    """The check above can fail: summing each step's levels from left to right (one chain)
    differs from the documented order in the last bits on these levels."""
    lv = _levels(7, 61, 12)
    total, _ = _reference(lv)
    chained = np.array([sum(float(v) for v in row) for row in lv])
    assert (chained != total).any()
