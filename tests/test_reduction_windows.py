"""The quantile sketch's direct counting: each cell's window of buckets (placed on its first
block, int16 counts moved into the octave rows before they could overflow) and the values
that fall outside it (counted by octave, growing the sketch as needed). Every path must give
the counts of the documented bucket keys, checked against numpy's own count of them."""

from __future__ import annotations

import numpy as np
import pytest

from swarmsim import reduction
from swarmsim.reduction import BLOCK, WINDOW, BlockReducer, QuantileSketch, reduce_levels


def _numpy_counts(x: np.ndarray) -> dict[str, np.ndarray]:
    """Per cell of ``x`` ``(R, cells)``: the bucket keys of its values (float64 bits made
    monotone, the low 52 - MANTISSA_BITS bits dropped) and how many values each holds,
    counted by numpy.unique: the sketch's content, computed without the sketch."""
    u = np.ascontiguousarray(x, dtype=np.float64).view(np.int64)
    keys = (u ^ ((u >> 63) & np.int64(0x7FFFFFFFFFFFFFFF))) >> (52 - reduction.MANTISSA_BITS)
    cell, bucket, count = [], [], []
    for c in range(x.shape[1]):
        k, n = np.unique(keys[:, c], return_counts=True)
        cell.append(np.full(k.size, c))
        bucket.append(k)
        count.append(n)
    return {
        "cell": np.concatenate(cell),
        "bucket": np.concatenate(bucket),
        "count": np.concatenate(count),
    }


def _assert_counts(sketch: QuantileSketch, x: np.ndarray) -> None:
    got = sketch.canonical()
    want = _numpy_counts(x)
    for name in ("cell", "bucket", "count"):
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    np.testing.assert_array_equal(got["lo"], x.min(axis=0) + 0.0)
    np.testing.assert_array_equal(got["hi"], x.max(axis=0) + 0.0)


def _drifting(rng: np.random.Generator, r: int) -> np.ndarray:
    """Cells whose first block lies far from the rest: the windows placed on it miss almost
    every later value (outside counting, octaves added, pool and octave lists grown)."""
    x = np.empty((r, 4))
    x[:BLOCK] = rng.normal(1.0, 1e-3, (BLOCK, 4))
    x[BLOCK:, 0] = rng.normal(1000.0, 50.0, r - BLOCK)
    x[BLOCK:, 1] = -np.exp(rng.uniform(-20, 20, r - BLOCK))  # 58 octaves, negative
    x[BLOCK:, 2] = rng.normal(0.0, 1.0, r - BLOCK)  # across zero
    x[BLOCK:, 3] = rng.normal(1.0, 0.05, r - BLOCK)  # near the window, partly in it
    return x


def test_values_outside_their_window_are_counted_by_octave():
    rng = np.random.default_rng(11)
    x = _drifting(rng, 3000)
    sketch = QuantileSketch(4)
    sketch.add(x)
    _assert_counts(sketch, x)
    assert sketch.keys.shape[1] > 4  # the octave lists grew (58 octaves in a cell)
    assert sketch.state[0] > 8  # and the pool of rows


def test_streamed_blocks_count_as_numpy_in_any_order_on_several_threads():
    rng = np.random.default_rng(12)
    x = np.concatenate([_drifting(rng, 1000), rng.lognormal(2.0, 0.3, (1000, 4))], axis=1)
    stats = reduce_levels(x.reshape(1000, 2, 4), threads=2)
    _assert_counts(stats.sketch, x)


def test_narrow_window_counts_are_moved_out_before_they_overflow():
    """40,000 values in one bucket of one cell (beyond int16's 32,767): the windows are
    folded into the int32 rows in time, whichever path adds the blocks."""
    rng = np.random.default_rng(13)
    x = np.empty((40_000, 3))
    x[:, 0] = 7.25  # one bucket
    x[:, 1] = rng.normal(20.0, 0.5, x.shape[0])  # a few dozen buckets, in the window
    x[:, 2] = rng.integers(0, 3, x.shape[0]) * 0.5 + 4.0  # three buckets
    sketch = QuantileSketch(3)
    sketch.add(x)
    _assert_counts(sketch, x)
    red = BlockReducer((1, 3), -(-x.shape[0] // BLOCK))
    for k, a in enumerate(range(0, x.shape[0], 4 * BLOCK)):
        red.add(4 * k, x[a : a + 4 * BLOCK].reshape(-1, 1, 3))
    _assert_counts(red.result().sketch, x)


def test_without_the_fold_the_narrow_counts_overflow_and_the_check_fails(monkeypatch):
    """The check above can fail: with the fold disabled, the count of 40,000 wraps around
    in int16 and differs from numpy's."""
    monkeypatch.setattr(reduction, "_WINDOW_MAX", 10**9)
    x = np.full((40_000, 1), 7.25)
    sketch = QuantileSketch(1)
    sketch.add(x)
    assert sketch.canonical()["count"].tolist() != [40_000]
    with pytest.raises(AssertionError):
        _assert_counts(sketch, x)


def test_a_window_spans_its_cells_usual_values():
    """The windows are placed on the first block's values (so later values fall in them):
    of a cell of levels around 17 with a spread of 0.3, nothing falls outside."""
    rng = np.random.default_rng(14)
    x = rng.normal(17.0, 0.3, (2000, 2))
    sketch = QuantileSketch(2)
    sketch.add(x[:BLOCK])
    u = x.view(np.int64)
    keys = u >> (52 - reduction.MANTISSA_BITS)  # positive values: the key is the bits
    assert ((keys >= sketch.base) & (keys < sketch.base + WINDOW)).all()
    sketch.add(x[BLOCK:])
    assert sketch.win[:, WINDOW].sum() == 0  # no value outside
    _assert_counts(sketch, x)
