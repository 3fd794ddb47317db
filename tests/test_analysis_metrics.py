"""Metrics on hand-built trajectories whose values are known in closed form."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from swarmsim.analysis import metrics as m
from swarmsim.analysis.stats import ci_separated, mean_ci, standardized_mean_difference


def tidy(levels: np.ndarray) -> pd.DataFrame:
    """Tidy frame of ``(R, T+1, 2N)`` levels, rows shuffled so order cannot matter."""
    r, t, b = levels.shape
    rep, step, row = np.meshgrid(np.arange(r), np.arange(t), np.arange(b), indexing="ij")
    frame = pd.DataFrame(
        {
            "replicate": rep.ravel(),
            "step": step.ravel(),
            "pp": row.ravel() // 2 + 1,
            "buffer": pd.Categorical(np.where(row.ravel() % 2 == 0, "input", "output")),
            "level": levels.ravel(),
        }
    )
    return frame.sample(frac=1.0, random_state=3).reset_index(drop=True)


def test_frame_round_trip_keeps_stacked_order():
    lv = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)
    np.testing.assert_array_equal(m.levels_from_frame(tidy(lv)), lv)


def test_frame_with_missing_row_is_rejected():
    frame = tidy(np.zeros((1, 3, 4))).iloc[1:]
    with pytest.raises(ValueError, match="rows"):
        m.levels_from_frame(frame)


def test_frame_with_bad_buffer_names_the_value():
    frame = tidy(np.zeros((1, 2, 2)))
    frame["buffer"] = frame["buffer"].astype(str).replace("input", "inbox")
    with pytest.raises(ValueError, match="inbox"):
        m.levels_from_frame(frame)


def test_spread_is_population_std():
    lv = np.array([[[1.0, 3.0, 1.0, 3.0], [2.0, 2.0, 2.0, 2.0]]])
    np.testing.assert_allclose(m.spread(tidy(lv)), [[1.0, 0.0]])


def test_distance_to_consensus_default_is_initial_mean():
    lv = np.array([[[0.0, 4.0], [1.0, 1.0]]])  # mean at step 0 is 2
    np.testing.assert_allclose(m.distance_to_consensus(lv), [[2.0, 1.0]])
    np.testing.assert_allclose(
        m.distance_to_consensus(lv, consensus=np.array([2.0, 1.0])), [[2.0, 0.0]]
    )


def test_consensus_value_counts_flows_and_disturbances():
    c = m.consensus_value(
        np.array([2.0, 2.0]), 3, flow=np.array([1.0, 0.0]), disturbances={2: np.array([0, -4.0])}
    )
    np.testing.assert_allclose(c, [2.0, 2.5, 1.0, 1.5])


def test_fluctuation_of_a_square_wave():
    t = np.arange(11)
    wave = np.where(t % 2 == 0, 1.0, -1.0)  # temporal std exactly 1 over an even-length window
    lv = np.stack([wave, 3 * wave], axis=1)[None]  # buffer stds 1 and 3
    assert m.fluctuation(lv, window=(1, 10)) == pytest.approx([2.0])
    with pytest.raises(ValueError, match="window"):
        m.fluctuation(lv, window=(5, 11))


def test_settling_and_recovery_steps():
    # spread: 5 for steps 0..9, 0 for 10..19, 5 at 20..24 (disturbance at 20), 0 afterwards.
    s = np.zeros(40)
    s[:10] = 5.0
    s[20:25] = 5.0
    lv = np.stack([s, -s], axis=1)[None]  # two buffers at +-s: spread = s
    np.testing.assert_allclose(m.spread(lv)[0], s)
    assert m.settling_step(lv, tol=1.0, until=20)[0] == 10
    np.testing.assert_array_equal(m.recovery_steps(lv, [20], tol=1.0), [[5.0]])
    assert np.isnan(m.settling_step(lv[:, :5], tol=1.0)[0])  # never settles in 5 steps
    # a run that leaves the band again is not settled until it re-enters for good
    assert m.settling_step(lv, tol=1.0)[0] == 25


def test_negative_steps_and_mass_balance():
    lv = np.array([[[1.0, -1.0], [0.5, 0.5], [-0.1, 2.0]]])
    assert m.negative_stock_steps(lv)[0] == 2
    err = m.mass_balance_error(
        lv, expected_total=np.array([0.0, 1.0, 2.0]), in_transit=np.array([[0.0, 0.0, 0.5]])
    )
    assert err[0] == pytest.approx(0.4)


def test_run_metrics_and_ensemble_table():
    rng = np.random.default_rng(0)
    lv = rng.normal(size=(30, 301, 4))
    per = m.run_metrics(tidy(lv[:3]), disturbance_steps=[150])
    assert list(per.columns) == ["replicate", *m.METRICS, "recovery_150"]
    table = m.ensemble_table(m.run_metrics(lv, disturbance_steps=[150]))
    row = table.set_index("metric").loc["fluctuation"]
    per_rep = np.array([[lv[r, 250:301, k].std() for k in range(4)] for r in range(30)]).mean(
        axis=1
    )
    assert row["mean"] == pytest.approx(per_rep.mean())
    assert row.ci_low < per_rep.mean() < row.ci_high
    assert row.n == 30


def test_mean_ci_coverage_at_a_fixed_seed():
    # 1000 intervals of 20 N(0, 1) samples: coverage 95%, binomial sd 0.7%; allow 3 sd.
    rng = np.random.default_rng(1)
    hits = sum(e.low <= 0.0 <= e.high for e in (mean_ci(rng.normal(size=20)) for _ in range(1000)))
    assert abs(hits / 1000 - 0.95) < 0.021


def test_mean_ci_counts_missing_and_separation():
    e = mean_ci(np.array([1.0, np.nan, 3.0]))
    assert (e.mean, e.n, e.missing) == (2.0, 2, 1)
    lo, hi = mean_ci(np.array([0.0, 0.1, 0.2])), mean_ci(np.array([5.0, 5.1, 5.2]))
    assert ci_separated(lo, hi) == -1 and ci_separated(hi, lo) == 1 and ci_separated(lo, lo) == 0


def test_standardized_mean_difference():
    a = np.array([[0.0], [2.0]])
    b = np.array([[2.0], [4.0]])  # pooled sd sqrt(2), difference -2
    np.testing.assert_allclose(standardized_mean_difference(a, b), [-np.sqrt(2)])


def test_estimate_text_with_one_value_has_no_nan_interval():
    e = mean_ci(np.array([144.0, np.nan, np.nan]))
    assert str(e) == "144 (one value, no interval; 2 missing)"
    assert str(mean_ci(np.array([np.nan]))) == "n/a (1 of 1 missing)"
