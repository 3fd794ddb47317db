"""``negative_steps`` of the compiled block metrics: steps with at least one level below 0,
counted per step only when a replicate holds a negative level at all (a flat scan first).
Checked against numpy's count on replicates with none, one, many negative levels, NaNs and
-0.0 (neither is below 0), for contiguous and strided input."""

from __future__ import annotations

import numpy as np

from swarmsim.metrics import negative_stock_steps, run_metrics


def _levels() -> np.ndarray:
    rng = np.random.default_rng(41)
    lv = rng.uniform(0.5, 9.0, (9, 40, 6))
    lv[1, 7, 3] = -1e-300  # one tiny negative level
    lv[2, :, 0] = -2.0  # every step
    lv[3, 5:9, :] = -0.5  # several buffers of a few steps: steps, not buffers, count
    lv[4, :, :] = -0.0  # not below 0
    lv[5, 3, 2] = np.nan  # not below 0
    lv[6, 39, 5] = -np.inf  # the last step
    lv[7, 0, 0] = -3.0  # the first step
    return lv


def test_negative_steps_are_numpys_count():
    lv = _levels()
    want = (lv < 0.0).any(axis=2).sum(axis=1)
    got = run_metrics(lv, disturbance_steps=())["negative_steps"].to_numpy()
    np.testing.assert_array_equal(got, want.astype(float))
    np.testing.assert_array_equal(negative_stock_steps(lv), want)
    assert want.tolist() == [0, 1, 40, 4, 0, 0, 1, 1, 0]  # the cases are what they claim


def test_strided_levels_count_the_same():
    lv = np.repeat(_levels(), 2, axis=2)[:, :, ::2]  # not contiguous
    assert not lv.flags.c_contiguous
    want = (lv < 0.0).any(axis=2).sum(axis=1)
    got = run_metrics(lv, disturbance_steps=())["negative_steps"].to_numpy()
    np.testing.assert_array_equal(got, want.astype(float))
