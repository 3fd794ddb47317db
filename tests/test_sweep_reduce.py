"""Streaming reductions: exact mean/std merged stably, quantiles within their stated error,
the same bits for any order of arrival, thread count and chunking; ``run --reduce`` and
``reduce = true``."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest

from swarmsim.aggregate import simulate_aggregate
from swarmsim.cli import run_reduce
from swarmsim.cli.main import main
from swarmsim.reduction import (
    ABSOLUTE_FLOOR,
    BLOCK,
    QUANTILES,
    RELATIVE_ERROR,
    BlockReducer,
    LevelStats,
    StatsAccumulator,
    merge_stats,
    reduce_levels,
    stats_frame,
    stream_reduce,
)
from swarmsim.scenario import load_scenario
from swarmsim.sweep import make_sweep, run_sweep
from swarmsim.sweep.metrics import replicate_metrics

EPS = np.finfo(np.float64).eps


def _chunks(x: np.ndarray, size: int) -> list[np.ndarray]:
    return [x[a : a + size] for a in range(0, x.shape[0], size)]


def _stats(x: np.ndarray, size: int, threads: int | None = None) -> LevelStats:
    return merge_stats([reduce_levels(c, threads) for c in _chunks(x, size)])


def _excess(x: np.ndarray, reported: np.ndarray, q: float) -> np.ndarray:
    """Per cell, ``|reported - numpy.quantile| / bound`` (``x`` ``(R, ...)``): the bound is
    RELATIVE_ERROR x the larger magnitude of the two order statistics numpy.quantile
    interpolates, plus ABSOLUTE_FLOOR, plus 4 ulps of that magnitude for the rounding of
    the interpolation (numpy's own and ours). At most 1 where the statement holds."""
    s = np.sort(x, axis=0)
    n = x.shape[0]
    h = n * q + (1 - q) - 1
    k = int(np.clip(np.floor(h), 0, n - 1))
    mag = np.maximum(np.abs(s[k]), np.abs(s[min(k + 1, n - 1)]))
    bound = RELATIVE_ERROR * mag + ABSOLUTE_FLOOR + 4 * EPS * mag
    want = np.quantile(x, q, axis=0)
    return np.abs(reported - want) / bound


def _assert_within(x: np.ndarray, st: LevelStats) -> float:
    """The statement holds for q05, q50, q95 in every cell; returns the largest error as a
    fraction of the bound."""
    worst = 0.0
    for q, got in zip(QUANTILES, st.quantiles(QUANTILES), strict=True):
        e = _excess(x, got, q)
        assert e.max() <= 1.0, (q, float(e.max()))
        worst = max(worst, float(e.max()))
    return worst


@pytest.mark.parametrize("size", [1, 7, 250, 5000])
def test_mean_and_std_are_those_of_all_replicates(size):
    rng = np.random.default_rng(1)
    x = rng.gamma(2.0, 3.0, size=(5000, 4, 3))
    st = _stats(x, size)
    assert st.n == 5000
    np.testing.assert_allclose(st.mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(st.std, x.std(axis=0, ddof=1), rtol=1e-12)


def test_the_merge_is_stable_where_the_sum_of_squares_is_not():
    """Levels 1e8 apart from their spread of 0.01: the textbook E[x^2] - E[x]^2 loses every
    digit; the pairwise update keeps the std to 1e-6 relative."""
    rng = np.random.default_rng(2)
    x = 1e8 + 0.01 * rng.standard_normal((4000, 2, 2))
    exact = np.std(x - 1e8, axis=0, ddof=1)
    st = _stats(x, 10)
    np.testing.assert_allclose(st.std, exact, rtol=1e-6)
    n = x.shape[0]
    naive = np.sqrt(np.maximum((x**2).sum(0) - x.sum(0) ** 2 / n, 0) / (n - 1))
    assert np.max(np.abs(naive - exact) / exact) > 0.5  # the check above can fail


def _regimes() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(3)
    r = 2_000
    straddle = rng.normal(0.0, 1.0, (r, 3, 2))
    straddle[:, 0, 0] = rng.normal(0.3, 1e-3, r)  # some cells near, not across, zero
    many = np.exp(rng.uniform(np.log(1e-5), np.log(1e5), (r, 2, 2)))  # 33 octaves
    many[::2] *= -1
    const = np.full((r, 2, 3), 7.3)
    const[:, 1] = -(2.0**-1030)  # a subnormal, constant
    return {
        "lognormal": rng.lognormal(3.0, 0.3, (r, 3, 2)),  # levels of material
        "negative": -rng.gamma(2.0, 5.0, (r, 2, 2)),
        "straddling zero": straddle,
        "many octaves, both signs": many,
        "constant cells": const,
        "all zero": np.zeros((r, 2, 2)),
        "zeros and negative zeros": np.where(rng.random((r, 2, 2)) < 0.5, 0.0, -0.0),
        "integers with ties": rng.poisson(3.0, (r, 2, 2)).astype(float) - 2.0,
        "tiny": 1e-300 * rng.lognormal(0.0, 1.0, (r, 2, 2)),
        "subnormal": 1e-315 * rng.lognormal(0.0, 1.0, (r, 2, 2)),
        "huge": 1e150 * rng.lognormal(0.0, 1.0, (r, 2, 2)),
        "one replicate": rng.normal(size=(1, 3, 2)),
        "two replicates": rng.normal(size=(2, 3, 2)),
        "not a multiple of the block": rng.normal(5.0, 2.0, (1001, 2, 2)),
    }


@pytest.mark.parametrize("name", list(_regimes()))
def test_quantiles_lie_within_the_stated_error_in_every_regime(name):
    x = _regimes()[name]
    st = _stats(x, 300)
    worst = _assert_within(x, st)
    if name in ("lognormal", "negative", "straddling zero", "not a multiple of the block"):
        assert worst > 0.1  # the bound is not vacuous: errors of its order occur
    if name in ("constant cells", "all zero", "one replicate"):
        for q, got in zip(QUANTILES, st.quantiles(), strict=True):  # exact
            np.testing.assert_array_equal(got, np.quantile(x, q, axis=0))


def test_minimum_and_maximum_are_exact():
    rng = np.random.default_rng(4)
    x = rng.normal(10.0, 3.0, (777, 3, 2))
    st = _stats(x, 100)
    np.testing.assert_array_equal(st.quantiles([0.0, 1.0])[0], x.min(axis=0))
    np.testing.assert_array_equal(st.quantiles([0.0, 1.0])[1], x.max(axis=0))


def test_a_cell_holding_a_nan_reports_nan_as_numpy_does():
    x = np.ones((100, 2, 2))
    x[5, 0, 1] = np.nan
    got = _stats(x, 64).quantiles()
    assert np.isnan(got[:, 0, 1]).all()
    assert not np.isnan(np.delete(got.reshape(3, -1), 1, axis=1)).any()
    assert np.isnan(np.quantile(x, 0.5, axis=0)[0, 1])


def test_a_sketch_one_bucket_off_fails_the_check():
    """A planted defect: every count moved one bucket up. The check above rejects it (so it
    can fail), while the true sketch of the same values passes."""
    rng = np.random.default_rng(5)
    x = rng.lognormal(3.0, 0.3, (2000, 3, 2))
    st = _stats(x, 500)
    _assert_within(x, st)
    sk = st.sketch
    sk.pool[:, 1:] = sk.pool[:, :-1].copy()  # counts of bucket j now in bucket j + 1
    sk.pool[:, 0] = 0
    with pytest.raises(AssertionError):
        _assert_within(x, st)


def _same_bits(a: LevelStats, b: LevelStats, moments: bool = True) -> None:
    for k, v in a.sketch.canonical().items():
        np.testing.assert_array_equal(v, b.sketch.canonical()[k], err_msg=k)
    assert a.quantiles().tobytes() == b.quantiles().tobytes()
    if moments:
        assert a.mean.tobytes() == b.mean.tobytes()
        assert a.m2.tobytes() == b.m2.tobytes()


def test_the_same_bits_for_any_chunking_threads_and_order_of_arrival():
    rng = np.random.default_rng(6)
    x = rng.normal(0.0, 1.0, (3000, 4, 3)) * np.exp(rng.normal(0, 3, (3000, 1, 1)))
    ref = _stats(x, x.shape[0], threads=1)
    for size in (BLOCK, 3 * BLOCK, 10 * BLOCK):  # multiples of the block: all the same bits
        _same_bits(ref, _stats(x, size, threads=2))
    for size in (1, 37, 500):  # any chunking: the quantiles' bits; mean/std to rounding
        other = _stats(x, size)
        _same_bits(ref, other, moments=False)
        np.testing.assert_allclose(other.mean, ref.mean, rtol=1e-12, atol=1e-15)
    parts = [reduce_levels(c) for c in _chunks(x, 2 * BLOCK)]
    acc = StatsAccumulator()
    for k in rng.permutation(len(parts)):
        acc.add(int(k), parts[k])
    _same_bits(ref, acc.result())
    with pytest.raises(ValueError, match="chunks missing"):
        StatsAccumulator().result()


def test_blocks_from_several_threads_in_any_order_give_the_chunk_statistics():
    """The streaming path: the step loop's threads hand blocks over in any order."""
    rng = np.random.default_rng(7)
    x = rng.gamma(3.0, 2.0, (1000, 5, 4))
    red = BlockReducer(x.shape[1:], -(-x.shape[0] // BLOCK))
    order = rng.permutation(-(-x.shape[0] // BLOCK))
    with ThreadPoolExecutor(3) as pool:
        list(pool.map(lambda i: red.add(int(i), x[i * BLOCK : (i + 1) * BLOCK]), order))
    _same_bits(merge_stats([reduce_levels(x, 1)]), merge_stats([red.result()]))
    with pytest.raises(ValueError, match="missing"):
        BlockReducer(x.shape[1:], 2).result()


@pytest.mark.parametrize("threads", [1, 2])
def test_streamed_statistics_and_metrics_are_those_of_the_full_levels(threads):
    """stream_reduce (batches reduced on the step loop's threads) against reduce_levels and
    replicate_metrics of simulate_aggregate's full arrays: the same bits."""
    sc = load_scenario("paper/case-2-2")
    first, count = 70, 150  # a start off the block grid, a short last batch
    stats, per, design = stream_reduce(sc, first, count, 3, 60, threads=threads)
    res = simulate_aggregate(sc, count, 3, 60, detail=(), first_replicate=first)
    _same_bits(merge_stats([reduce_levels(res.levels)]), merge_stats([stats]))
    want = replicate_metrics(sc, res.levels, res.mass_balance_error(), first)
    assert list(per.columns) == list(want.columns)
    for col in want.columns:
        np.testing.assert_array_equal(per[col].to_numpy(), want[col].to_numpy(), err_msg=col)
    assert per.attrs["horizons"] == want.attrs["horizons"]
    assert design.to_dict() == res.design.to_dict()


def test_run_reduce_writes_the_statistics_of_the_full_run(tmp_path, monkeypatch):
    monkeypatch.setattr(run_reduce, "REDUCE_CHUNK", 64)  # three chunks of this run
    args = ["paper/case-2-3", "-R", "150", "--seed", "4", "--steps", "200", "--quiet"]
    assert main(["run", *args, "--reduce", "--out", str(tmp_path / "red")]) == 0
    assert main(["run", *args, "--out", str(tmp_path / "full")]) == 0
    monkeypatch.setattr(run_reduce, "REDUCE_CHUNK", 128)
    assert main(["run", *args, "--reduce", "--out", str(tmp_path / "red2")]) == 0
    stats = pd.read_parquet(tmp_path / "red" / "stats.parquet")
    assert list(stats.columns) == ["step", "pp", "buffer", "mean", "std", "q05", "q50", "q95"]
    assert not (tmp_path / "red" / "trajectories.parquet").exists()
    assert stats.equals(pd.read_parquet(tmp_path / "red2" / "stats.parquet"))
    full = pd.read_parquet(tmp_path / "full" / "trajectories.parquet")
    g = full.groupby(["step", "pp", "buffer"], observed=True)["level"]
    want = pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=1)}).reset_index()
    assert stats[["step", "pp"]].equals(want[["step", "pp"]])
    np.testing.assert_allclose(stats["mean"], want["mean"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(stats["std"], want["std"], rtol=1e-9, atol=1e-12)
    levels = full.sort_values(["replicate", "step", "pp", "buffer"])["level"].to_numpy()
    levels = levels.reshape(150, -1)
    for q in QUANTILES:
        assert _excess(levels, stats[f"q{round(q * 100):02d}"].to_numpy(), q).max() <= 1.0
    summary = json.loads((tmp_path / "red" / "summary.json").read_text())
    assert summary["reduced"] and summary["quantile_error"]["relative"] == 2.0**-8
    metrics = pd.read_parquet(tmp_path / "red" / "metrics.parquet")
    assert metrics["replicate"].tolist() == list(range(150))
    assert {"fluctuation", "settling_step", "mass_balance_error"} <= set(metrics.columns)


def test_a_reduced_sweep_is_the_same_on_one_and_two_workers(tmp_path):
    table = {
        "scenario": "paper/case-2-2",
        "replicates": 30,
        "seed": 2,
        "steps": 100,
        "chunk": 8,
        "reduce": True,
        "grid": {"control.gain": [0.5, 1.0]},
    }
    spec = make_sweep(table, "reduced.toml")
    one = run_sweep(spec, tmp_path / "one", workers=1)
    run_sweep(spec, tmp_path / "two", workers=2)
    assert one.ok
    files = sorted(p.name for p in (tmp_path / "one" / "points" / "0").iterdir())
    assert files == [
        "metrics.parquet",
        "point.json",
        "scenario.toml",
        "stats.parquet",
        "summary.json",
    ]
    for p in (tmp_path / "one").rglob("*.parquet"):
        other = tmp_path / "two" / p.relative_to(tmp_path / "one")
        assert p.read_bytes() == other.read_bytes(), p
    summary = json.loads((tmp_path / "one" / "points" / "0" / "summary.json").read_text())
    assert summary["quantile_error"]["relative"] == RELATIVE_ERROR
    assert len(stats_frame(LevelStats.from_levels(np.zeros((2, 3, 4))))) == 12
