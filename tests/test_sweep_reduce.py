"""Streaming reductions: exact mean/std merged stably, quantiles within their stated rank
error, the same bits for any order of arrival; ``run --reduce`` and ``reduce = true``."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from swarmsim.cli import run_reduce
from swarmsim.cli.main import main
from swarmsim.reduction import LevelStats, StatsAccumulator, merge_stats, stats_frame
from swarmsim.sweep import make_sweep, run_sweep


def _chunks(x: np.ndarray, size: int) -> list[np.ndarray]:
    return [x[a : a + size] for a in range(0, x.shape[0], size)]


@pytest.mark.parametrize("size", [1, 7, 250, 5000])
def test_mean_and_std_are_those_of_all_replicates(size):
    rng = np.random.default_rng(1)
    x = rng.gamma(2.0, 3.0, size=(5000, 4, 3))
    st = merge_stats([LevelStats.from_levels(c, 64) for c in _chunks(x, size)], 64)
    assert st.n == 5000
    np.testing.assert_allclose(st.mean, x.mean(axis=0), rtol=1e-13)
    np.testing.assert_allclose(st.std, x.std(axis=0, ddof=1), rtol=1e-12)


def test_the_merge_is_stable_where_the_sum_of_squares_is_not():
    """Levels 1e8 apart from their spread of 0.01: the textbook E[x^2] - E[x]^2 loses every
    digit; the pairwise update keeps the std to 1e-6 relative."""
    rng = np.random.default_rng(2)
    x = 1e8 + 0.01 * rng.standard_normal((4000, 2, 2))
    exact = np.std(x - 1e8, axis=0, ddof=1)
    st = merge_stats([LevelStats.from_levels(c) for c in _chunks(x, 10)])
    np.testing.assert_allclose(st.std, exact, rtol=1e-6)
    n = x.shape[0]
    naive = np.sqrt(np.maximum((x**2).sum(0) - x.sum(0) ** 2 / n, 0) / (n - 1))
    assert np.max(np.abs(naive - exact) / exact) > 0.5  # the check above can fail


def test_quantiles_are_exact_while_every_value_is_kept():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(900, 5, 2))
    st = merge_stats([LevelStats.from_levels(c, 1000) for c in _chunks(x, 100)], 1000)
    assert st.rank_error() == 0.0
    for q in (0.05, 0.5, 0.95):
        np.testing.assert_array_equal(st.quantile(q), np.quantile(x, q, axis=0))


@pytest.mark.parametrize("points", [50, 200])
def test_quantiles_lie_within_the_stated_rank_error(points):
    rng = np.random.default_rng(4)
    x = rng.lognormal(0.0, 1.0, size=(20_000, 6, 2))
    st = merge_stats([LevelStats.from_levels(c, points) for c in _chunks(x, 700)], points)
    bound = st.rank_error()
    assert 0 < bound < 12 / points  # log2(29 chunks) + 1 compressing levels at most
    for q in (0.05, 0.5, 0.95):
        rank = (x <= st.quantile(q)).mean(axis=0)
        assert np.abs(rank - q).max() <= bound + 1 / x.shape[0]


def test_any_order_of_arrival_gives_the_same_bits():
    rng = np.random.default_rng(5)
    parts = [LevelStats.from_levels(c, 40) for c in _chunks(rng.normal(size=(3000, 3, 2)), 130)]
    ordered = merge_stats(parts, 40)
    acc = StatsAccumulator(40)
    for k in rng.permutation(len(parts)):
        acc.add(int(k), parts[k])
    shuffled = acc.result()
    for name in ("mean", "m2", "summary"):
        np.testing.assert_array_equal(getattr(shuffled, name), getattr(ordered, name))
    with pytest.raises(ValueError, match="chunks missing"):
        StatsAccumulator().result()


def test_run_reduce_writes_the_statistics_of_the_full_run(tmp_path, monkeypatch):
    monkeypatch.setattr(run_reduce, "REDUCE_CHUNK", 40)  # four chunks of this run
    args = ["paper/case-2-3", "-R", "150", "--seed", "4", "--steps", "200", "--quiet"]
    assert main(["run", *args, "--reduce", "--out", str(tmp_path / "red")]) == 0
    assert main(["run", *args, "--out", str(tmp_path / "full")]) == 0
    stats = pd.read_parquet(tmp_path / "red" / "stats.parquet")
    assert list(stats.columns) == ["step", "pp", "buffer", "mean", "std", "q05", "q50", "q95"]
    assert not (tmp_path / "red" / "trajectories.parquet").exists()
    full = pd.read_parquet(tmp_path / "full" / "trajectories.parquet")
    g = full.groupby(["step", "pp", "buffer"], observed=True)["level"]
    want = pd.DataFrame({"mean": g.mean(), "std": g.std(ddof=1)}).reset_index()
    assert stats[["step", "pp"]].equals(want[["step", "pp"]])
    np.testing.assert_allclose(stats["mean"], want["mean"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(stats["std"], want["std"], rtol=1e-9, atol=1e-12)
    q = g.quantile(0.95).to_numpy()  # 150 values: all kept, so exact
    np.testing.assert_allclose(stats["q95"], q, rtol=1e-12)
    summary = json.loads((tmp_path / "red" / "summary.json").read_text())
    assert summary["reduced"] and summary["quantile_rank_error"] == 0.0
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
    assert files == ["metrics.parquet", "point.json", "scenario.toml", "stats.parquet", "summary.json"]
    for p in (tmp_path / "one").rglob("*.parquet"):
        other = tmp_path / "two" / p.relative_to(tmp_path / "one")
        assert p.read_bytes() == other.read_bytes(), p
    assert len(stats_frame(LevelStats.from_levels(np.zeros((2, 3, 4))))) == 12
