"""The simulator's per-replicate metrics (swarmsim.metrics): the compiled block computation
against plain NumPy / Python definitions written here, run_metrics against the public
functions (bit for bit), the edge cases (censored, no / several disturbances, T = 0 and 1,
negative stock, values exactly at the tolerance) and blocks on threads."""

from __future__ import annotations

import dataclasses
import math
import random
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from swarmsim import metrics as m
from swarmsim import metrics_kernel as mk
from swarmsim.aggregate import simulate_aggregate
from swarmsim.scenario import load_scenario
from swarmsim.scenario.model import Disturbance
from swarmsim.sweep.metrics import replicate_metrics

# --- plain definitions, independent of the code under test ------------------------------------


def ref_stay_below(s_row: np.ndarray, start: int, end: int, tol: float) -> float:
    """First t in [start, end) with every s[t:end] <= tol, by brute force; NaN if none."""
    for t in range(start, end):
        if all(v <= tol for v in s_row[t:end]):
            return float(t)
    return math.nan


def ref_metrics(lv, transit, expected, consensus, window, ds, tol, s=None):
    """The metrics by their definitions with NumPy reductions. ``s``: the spread to time
    settling on (default numpy.std), so that the event logic can be checked exactly."""
    t1 = lv.shape[1]
    s = lv.std(axis=2) if s is None else s
    lo, hi = window
    until = ds[0] if ds else t1
    cols = {
        "spread_final": s[:, -1],
        "spread_window": s[:, lo : hi + 1].mean(axis=1),
        "distance_final": np.sqrt(((lv[:, -1, :] - consensus) ** 2).mean(axis=1)),
        "fluctuation": lv[:, lo : hi + 1, :].std(axis=1).mean(axis=1),
        "settling_step": np.array([ref_stay_below(r, 0, until, tol) for r in s]),
        "negative_steps": (lv < 0).any(axis=2).sum(axis=1).astype(float),
    }
    for k, d in enumerate(ds):
        end = ds[k + 1] if k + 1 < len(ds) else t1
        cols[f"recovery_{d}"] = np.array([ref_stay_below(r, d, end, tol) - d for r in s])
    if transit is not None:
        cols["mass_balance_error"] = np.abs(lv.sum(axis=2) + transit - expected).max(axis=1)
    return cols


def random_levels(seed: int, r: int, t1: int, n: int) -> np.ndarray:
    """Levels that start spread out and contract towards 10 (some replicates settle, some not),
    with a few negative values."""
    rng = np.random.default_rng(seed)
    decay = np.exp(-np.arange(t1) / 5.0)[None, :, None]
    scale = rng.uniform(0.2, 5.0, size=(r, 1, 1))
    return 10.0 + rng.normal(0.0, 6.0, size=(r, t1, n)) * (decay + 0.05 * scale)


def assert_columns(frame, expected: dict, rtol: float) -> None:
    for col, want in expected.items():
        got = frame[col].to_numpy()
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=col)
        np.testing.assert_allclose(got, want, rtol=rtol, atol=0.0, err_msg=col)


# --- run_metrics and the block computation against the definitions ---------------------------


@pytest.mark.parametrize(
    ("t1", "ds", "window"),
    [
        (61, (), (40, 60)),  # no disturbances
        (61, (20,), (40, 60)),
        (61, (12, 30, 45), (50, 60)),  # several
        (2, (), (0, 1)),  # T = 1
    ],
)
def test_run_metrics_matches_the_definitions(t1, ds, window):
    lv = random_levels(7, 40, t1, 6)
    lv[3, t1 // 2, 2] = -0.5  # negative stock at one step
    cons = 10.25
    frame = m.run_metrics(lv, disturbance_steps=ds, consensus=cons, window=window, tol=1.0)
    assert list(frame.columns) == ["replicate", *m.METRICS, *(f"recovery_{d}" for d in ds)]
    # the values (not the settling logic, which is checked exactly below) to rounding
    ref = ref_metrics(lv, None, None, cons, window, ds, 1.0)
    timed = ("settling_step", "negative_steps", *(f"recovery_{d}" for d in ds))
    assert_columns(frame, {k: v for k, v in ref.items() if k not in timed}, rtol=1e-13)
    # the event logic exactly, on the spread the metrics computed
    ref = ref_metrics(lv, None, None, cons, window, ds, 1.0, s=m.spread(lv))
    assert_columns(frame, {k: ref[k] for k in timed}, rtol=0.0)
    assert frame.negative_steps[3] >= 1


def test_the_generated_data_has_settled_censored_and_recovering_replicates():
    """The data of the test above covers the cases it is meant to (else it proves little)."""
    lv = random_levels(7, 40, 61, 6)
    frame = m.run_metrics(lv, disturbance_steps=(12, 30, 45), window=(50, 60), tol=1.0)
    for col in ("settling_step", "recovery_12", "recovery_30", "recovery_45"):
        assert frame[col].isna().any() and frame[col].notna().any(), col
    assert (frame.negative_steps > 0).any()


def test_run_metrics_equals_the_public_functions_bit_for_bit():
    lv = random_levels(3, 30, 81, 12)
    cons = np.linspace(9.0, 10.5, 81)
    ds = [20, 50]
    frame = m.run_metrics(lv, disturbance_steps=ds, consensus=cons, window=(60, 80), tol=1.2)
    s = m.spread(lv)
    np.testing.assert_array_equal(frame.spread_final, s[:, -1])
    np.testing.assert_array_equal(frame.distance_final, m.distance_to_consensus(lv, cons)[:, -1])
    np.testing.assert_array_equal(frame.fluctuation, m.fluctuation(lv, (60, 80)))
    np.testing.assert_array_equal(frame.settling_step, m.settling_step(lv, 1.2, until=20))
    rec = m.recovery_steps(lv, ds, 1.2)
    np.testing.assert_array_equal(frame.recovery_20, rec[:, 0])
    np.testing.assert_array_equal(frame.recovery_50, rec[:, 1])
    np.testing.assert_array_equal(frame.negative_steps, m.negative_stock_steps(lv))
    np.testing.assert_allclose(frame.spread_window, s[:, 60:81].mean(axis=1), rtol=1e-14)
    # without a consensus: each replicate's mean level at step 0
    free = m.run_metrics(lv, disturbance_steps=ds)
    np.testing.assert_array_equal(free.distance_final, m.distance_to_consensus(lv)[:, -1])
    np.testing.assert_allclose(
        free.distance_final,
        np.sqrt(((lv[:, -1] - lv[:, 0].mean(axis=1, keepdims=True)) ** 2).mean(axis=1)),
        rtol=1e-13,
    )


def test_public_functions_match_numpy():
    lv = random_levels(11, 20, 31, 5)  # 2N = 5: the tail of the four partial sums
    np.testing.assert_allclose(m.spread(lv), lv.std(axis=2), rtol=1e-13)
    np.testing.assert_allclose(
        m.distance_to_consensus(lv, 9.5), np.sqrt(((lv - 9.5) ** 2).mean(axis=2)), rtol=1e-13
    )
    np.testing.assert_allclose(
        m.fluctuation(lv, (10, 30)), lv[:, 10:31].std(axis=1).mean(axis=1), rtol=1e-13
    )
    np.testing.assert_array_equal(m.negative_stock_steps(lv), (lv < 0).any(axis=2).sum(axis=1))
    exp = np.linspace(50.0, 52.0, 31)
    tr = np.random.default_rng(0).normal(size=(20, 31))
    np.testing.assert_allclose(
        m.mass_balance_error(lv, exp, tr),
        np.abs(lv.sum(axis=2) + tr - exp).max(axis=1),
        rtol=1e-13,
    )


def test_nan_levels_propagate_as_numpy_does():
    lv = random_levels(2, 3, 21, 4)
    lv[1, 5, 0] = np.nan
    s = m.spread(lv)
    assert np.isnan(s[1, 5]) and np.isfinite(s[0]).all()
    # NaN counts as "not below": replicate 1 settles after it
    np.testing.assert_array_equal(m.settling_step(lv, 100.0), [0.0, 6.0, 0.0])
    err = m.mass_balance_error(lv, np.zeros(21))
    assert np.isnan(err[1]) and np.isfinite(err[[0, 2]]).all()


# --- the edge cases --------------------------------------------------------------------------


def two_buffers(spread_series: np.ndarray, centre: float = 10.0) -> np.ndarray:
    """One replicate of two buffers at ``centre +- s(t)``: its spread is exactly s(t) (for
    values exact in binary)."""
    s = np.asarray(spread_series, dtype=float)
    return np.stack([centre + s, centre - s], axis=1)[None]


def test_exactly_at_the_tolerance_counts_as_settled():
    tol = 1.5
    above = np.nextafter(tol, np.inf)
    s = np.array([4.0, 2.0, tol, tol, 0.5, tol, 0.0])
    lv = two_buffers(s, centre=0.0)
    np.testing.assert_array_equal(m.spread(lv)[0], s)  # the construction is exact
    assert m.run_metrics(lv, disturbance_steps=(), tol=tol).settling_step[0] == 2
    s2 = s.copy()
    s2[5] = above  # one ulp above the tolerance: settled only after it
    lv2 = two_buffers(s2, centre=0.0)
    assert m.spread(lv2)[0, 5] == above
    assert m.run_metrics(lv2, disturbance_steps=(), tol=tol).settling_step[0] == 6
    # ending above the tolerance: never settled (censored)
    s3 = s.copy()
    s3[-1] = above
    assert np.isnan(
        m.run_metrics(two_buffers(s3, 0.0), disturbance_steps=(), tol=tol).settling_step[0]
    )


def test_zero_and_one_step_runs():
    one = two_buffers(np.array([1.0]))  # T = 0: the initial state only
    frame = m.run_metrics(one, disturbance_steps=(5,), tol=1.5)  # a disturbance past T: none
    assert list(frame.columns) == ["replicate", *m.METRICS]
    row = frame.iloc[0]
    assert (row.spread_final, row.spread_window, row.fluctuation) == (1.0, 1.0, 0.0)
    assert row.settling_step == 0 and row.negative_steps == 0
    assert frame.attrs["horizons"] == {"settling_step": 1.0}
    assert np.isnan(m.run_metrics(one, disturbance_steps=(), tol=0.5).settling_step[0])
    two = two_buffers(np.array([3.0, 1.0]))  # T = 1: window (0, 1)
    frame = m.run_metrics(two, disturbance_steps=(1,), tol=1.5)
    row = frame.iloc[0]
    assert (row.spread_final, row.spread_window, row.fluctuation) == (1.0, 2.0, 1.0)
    # settling counted before the disturbance at 1 (step 0 only, above tol); recovery at 1
    assert np.isnan(row.settling_step) and row.recovery_1 == 0
    assert frame.attrs["horizons"] == {"settling_step": 1.0, "recovery_1": 1.0}


def test_several_disturbances_each_window_until_the_next():
    # spread: 5 until 10, 0 until 20 (disturbed at 20), 5 until 24, 0 until 30 (disturbed at
    # 30), 5 to the end: settled at 10, recovered 4 steps after 20, never after 30.
    s = np.zeros(40)
    s[:10] = 5.0
    s[20:24] = 5.0
    s[30:] = 5.0
    # duplicates, one at step 0 (part of the initial state) and one past the end are dropped
    frame = m.run_metrics(two_buffers(s), disturbance_steps=[30, 0, 20, 30, 99], tol=1.0)
    row = frame.iloc[0]
    assert row.settling_step == 10 and row.recovery_20 == 4 and np.isnan(row.recovery_30)
    assert frame.attrs["horizons"] == {
        "settling_step": 20.0,
        "recovery_20": 10.0,
        "recovery_30": 10.0,
    }


def test_negative_stock_counts_steps_not_buffers():
    lv = np.array([[[1.0, -1.0, -2.0], [0.5, 0.5, 0.0], [-0.1, 2.0, 3.0], [-0.0, 1.0, 1.0]]])
    assert m.negative_stock_steps(lv)[0] == 2  # -0.0 is not negative
    assert m.run_metrics(lv, disturbance_steps=()).negative_steps[0] == 2.0


def test_bad_windows_and_shapes_are_refused():
    lv = random_levels(1, 2, 11, 4)
    for window in ((8, 5), (5, 5), (-1, 5)):
        with pytest.raises(ValueError, match=r"window \(-?\d, 5\) must satisfy"):
            m.run_metrics(lv, disturbance_steps=(), window=window)
    # a window past the end is clipped to the run (steps 9 .. 10 here)
    np.testing.assert_array_equal(
        m.run_metrics(lv, disturbance_steps=(), window=(250, 300)).fluctuation,
        m.fluctuation(lv, (9, 10)),
    )
    spec = m.MetricSpec.build(10, (), expected=np.zeros(11))
    with pytest.raises(ValueError, match=r"\(b, 11, 2N\)"):
        spec.compute(lv[:, :5], None, spec.empty(2))
    with pytest.raises(ValueError, match="transit"):
        spec.compute(lv, None, spec.empty(2))
    with pytest.raises(ValueError, match="out of shape"):
        spec.compute(lv, np.zeros((2, 11)), np.empty((2, 3)))


# --- mass balance: one expected total ---------------------------------------------------------


def test_expected_total_by_hand():
    x0 = np.array([2.0, 2.0, 1.0])
    total = m.expected_total(
        x0, 4, flow=np.array([0.5, 0.0, -0.25]), disturbances={0: np.array([1.0, 0, 0]), 2: -3.0}
    )
    # 5 + 1 at step 0, then +0.25 per step, -3 from step 2
    np.testing.assert_array_equal(total, [6.0, 6.25, 3.5, 3.75, 4.0])
    np.testing.assert_array_equal(
        m.consensus_value(x0, 4, np.array([0.5, 0.0, -0.25]), {0: np.array([1.0, 0, 0])}),
        np.array([6.0, 6.25, 6.5, 6.75, 7.0]) / 3,
    )


def test_replicate_metrics_and_blocks_on_a_simulated_run():
    """A disturbed scenario with flows: replicate_metrics, the block computation on threads
    (blocks of 64 in shuffled order, several at once) and the definitions agree."""
    sc = load_scenario("paper/case-1")
    res = simulate_aggregate(sc, 300, seed=5, detail=(), first_replicate=40)
    lv, tr = res.levels, res.in_transit
    per = replicate_metrics(sc, lv, res.mass_balance_error(), 40)
    assert list(per.replicate) == list(range(40, 340))
    assert per.columns[-1] == "mass_balance_error"
    spec = m.MetricSpec.for_scenario(sc, sc.steps)
    assert spec.columns == tuple(per.columns[1:])
    out = spec.empty(300)
    out[:] = np.nan
    blocks = [(a, min(a + 64, 300)) for a in range(0, 300, 64)]
    random.Random(1).shuffle(blocks)
    with ThreadPoolExecutor(3) as pool:
        list(
            pool.map(
                lambda ab: spec.compute(lv[ab[0] : ab[1]], tr[ab[0] : ab[1]], out[ab[0] : ab[1]]),
                blocks,
            )
        )
    streamed = spec.frame(out, 40)
    assert streamed.attrs == per.attrs
    # one definition: the same values bit for bit, mass balance included
    for col in per.columns:
        np.testing.assert_array_equal(streamed[col], per[col], err_msg=col)
    expected = m.scenario_expected_total(sc, sc.steps)
    cons = m.scenario_consensus(sc, sc.steps)[-1]
    ref = ref_metrics(lv, tr, expected, cons, (250, 300), [150], m.SETTLE_TOL, s=m.spread(lv))
    # the mass balance is rounding noise here: compared on the scale of the total (~100)
    err = ref.pop("mass_balance_error")
    np.testing.assert_allclose(per.mass_balance_error, err, rtol=0, atol=1e-14 * expected.max())
    assert_columns(per, ref, rtol=1e-12)
    assert (per.mass_balance_error < 1e-9).all()
    assert (per.settling_step < 150).all()


def test_mass_balance_sees_a_leak():
    """A unit of material lost at step 100 of one replicate shows as an error of 1 there."""
    sc = load_scenario("paper/case-1")
    res = simulate_aggregate(sc, 4, seed=2, detail=())
    lv = res.levels.copy()
    lv[2, 100:, 0] -= 1.0
    spec = m.MetricSpec.for_scenario(sc, sc.steps)
    out = spec.empty(4)
    spec.compute(lv, res.in_transit, out)
    err = out[:, -1]
    assert err[2] == pytest.approx(1.0, abs=1e-9)
    assert (np.delete(err, 2) < 1e-9).all()
    res.levels = lv
    np.testing.assert_array_equal(np.abs(res.mass_balance_error()).max(axis=1), err)


def test_scenario_without_disturbances_has_no_recovery_column():
    sc = dataclasses.replace(load_scenario("paper/case-1"), disturbances=())
    spec = m.MetricSpec.for_scenario(sc, sc.steps, mass_balance=False)
    assert spec.columns == tuple(m.METRICS)
    assert spec.horizons == {"settling_step": float(sc.steps + 1)}
    sc2 = dataclasses.replace(sc, disturbances=(Disturbance(40, 0, "input", 2.0),))
    assert m.MetricSpec.for_scenario(sc2, sc.steps).columns[-2:] == (
        "recovery_40",
        "mass_balance_error",
    )


def test_the_block_computation_releases_the_gil():
    """nogil is what lets streaming callbacks on several threads compute at once."""
    for fn in (mk.block_metrics, mk.spread_rows, mk.balance_rows):
        assert fn.targetoptions.get("nogil") is True


def test_metrics_of_a_streamed_run_equal_those_of_the_whole_run():
    """The streaming path (stream_aggregate's batches on two threads, MetricSpec.compute in the
    callback into the batch's rows) gives replicate_metrics' table bit for bit."""
    from swarmsim.aggregate import stream_aggregate

    sc = load_scenario("paper/case-2-2")
    first, count = 30, 150
    spec = m.MetricSpec.for_scenario(sc, sc.steps)
    out = spec.empty(count)
    out[:] = np.nan
    seen = []

    def on_batch(a: int, levels: np.ndarray, transit: np.ndarray) -> None:
        seen.append(a)
        spec.compute(levels, transit, out[a - first : a - first + levels.shape[0]])

    stream_aggregate(sc, count, 9, first_replicate=first, on_batch=on_batch, threads=2)
    assert sorted(seen) == [30, 94, 158]
    res = simulate_aggregate(sc, count, 9, detail=(), first_replicate=first)
    whole = replicate_metrics(sc, res.levels, res.mass_balance_error(), first)
    streamed = spec.frame(out, first)
    assert streamed.attrs == whole.attrs and list(streamed.columns) == list(whole.columns)
    for col in whole.columns:
        np.testing.assert_array_equal(streamed[col], whole[col], err_msg=col)
