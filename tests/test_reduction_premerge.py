"""A chunk's statistics pre-merged where they are computed (:meth:`ChunkStats.premerged`, what a
sweep's task sends back) merge to the same bits as its blocks one by one, for any chunk size,
place and order of arrival; a sketch pickles without its zeros and comes back the same."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest

from swarmsim.cli.run_reduce import reduce_replicates
from swarmsim.reduction import (
    BLOCK,
    LevelStats,
    QuantileSketch,
    StatsAccumulator,
    merge_stats,
    reduce_levels,
    stats_frame,
)
from swarmsim.sweep import make_sweep, run_sweep


def _same_bits(a: LevelStats, b: LevelStats) -> None:
    assert a.n == b.n
    assert a.mean.tobytes() == b.mean.tobytes()
    assert a.m2.tobytes() == b.m2.tobytes()
    for k, v in a.sketch.canonical().items():
        np.testing.assert_array_equal(v, b.sketch.canonical()[k], err_msg=k)


def _parts(x: np.ndarray, size: int) -> list:
    return [reduce_levels(x[a : a + size], threads=1) for a in range(0, x.shape[0], size)]


def _offsets(parts: list) -> list[int]:
    return np.cumsum([0] + [p.counts.size for p in parts[:-1]]).tolist()


@pytest.fixture(scope="module")
def levels() -> np.ndarray:
    rng = np.random.default_rng(11)
    # 2,011 replicates: 32 blocks of 64 and a short last one of 27
    return rng.normal(5.0, 2.0, (2011, 7, 3)) * np.exp(rng.normal(0, 2, (2011, 1, 1)))


@pytest.mark.parametrize("size", [BLOCK, 3 * BLOCK, 5 * BLOCK, 8 * BLOCK, 13 * BLOCK, 100, 2500])
def test_premerged_chunks_merge_to_the_bits_of_their_blocks(levels, size):
    parts = _parts(levels, size)
    want = merge_stats(parts)
    merged = [p.premerged(o) for p, o in zip(parts, _offsets(parts), strict=True)]
    _same_bits(want, merge_stats(merged))
    # in any order of arrival, and mixed with chunks sent block by block
    rng = np.random.default_rng(size)
    acc = StatsAccumulator()
    for k in rng.permutation(len(parts)):
        acc.add(int(k), merged[k] if k % 2 else parts[k])
    _same_bits(want, acc.result())


def test_a_chunk_sends_a_few_subtrees_instead_of_every_block(levels):
    parts = _parts(levels, 13 * BLOCK)  # 13 blocks per chunk: 1101 in binary
    first = parts[0].premerged(0)
    assert first.block_sizes().tolist() == [8, 4, 1]
    second = parts[1].premerged(13)  # blocks 13 .. 25: 1, 2, 8, 2
    assert second.block_sizes().tolist() == [1, 2, 8, 2]
    assert second.counts.sum() == parts[1].counts.sum()
    assert second.means.shape == (4, parts[1].means.shape[1])


def test_a_chunk_merged_for_another_place_is_refused(levels):
    parts = _parts(levels, 5 * BLOCK)
    acc = StatsAccumulator()
    acc.add(0, parts[0].premerged(0))
    with pytest.raises(ValueError, match="after 6 blocks, but 5 blocks come before it"):
        acc.add(1, parts[1].premerged(6))
    with pytest.raises(ValueError, match="merged already"):
        parts[0].premerged(0).premerged(0)
    with pytest.raises(ValueError, match="must be >= 0"):
        parts[0].premerged(-1)


def test_a_sketch_pickles_without_its_zeros_and_comes_back_the_same(levels):
    x = levels.reshape(levels.shape[0], -1)
    sk = QuantileSketch(x.shape[1])
    sk.add(x[:1000])
    blob = pickle.dumps(sk, protocol=pickle.HIGHEST_PROTOCOL)
    back = pickle.loads(blob)
    assert len(blob) < sk.pool.nbytes / 2  # the pool is mostly zeros
    for k, v in sk.canonical().items():
        np.testing.assert_array_equal(v, back.canonical()[k], err_msg=k)
    np.testing.assert_array_equal(sk.quantiles(), back.quantiles())
    # it goes on counting and merging as the sketch it came from
    back.add(x[1000:])
    sk.add(x[1000:])
    other = QuantileSketch(x.shape[1])
    other.add(x[:500])
    want, got = sk.merge(other).canonical(), back.merge(other).canonical()
    for k, v in want.items():
        np.testing.assert_array_equal(v, got[k], err_msg=k)


def test_a_reduced_sweep_on_two_workers_gives_the_bits_of_run_reduce(tmp_path):
    """Chunks of 3 blocks (never a whole subtree at most places) and a short last one."""
    table = {
        "scenario": "paper/case-2-2",
        "replicates": 1000,
        "seed": 4,
        "steps": 40,
        "chunk": 3 * BLOCK,
        "reduce": True,
        "points": [{"control.gain": 0.6}],
    }
    spec = make_sweep(table, "premerge.toml")
    assert run_sweep(spec, tmp_path / "sweep", workers=2).ok
    # what `swarmsim run --reduce` of the point's scenario computes and writes
    stats, _, _ = reduce_replicates(spec.points[0].scenario, 1000, 4, 40)
    got = pd.read_parquet(tmp_path / "sweep" / "points" / "0" / "stats.parquet")
    pd.testing.assert_frame_equal(got, stats_frame(stats), check_exact=True)
