"""A reduced sweep's point with the default chunk gives the same statistics, to the bit, as
``swarmsim run --reduce`` of the point's scenario (issue 10, item 3: a point's results are
those of the run). Means and standard deviations are merged over blocks of 64 replicates in
a fixed tree, so a chunk that is not a multiple of 64 cuts blocks differently and changes
them in the last bits; the default chunk must be one."""

from __future__ import annotations

import numpy as np

import swarmsim.sweep.spec as spec_module
from swarmsim.cli.run_reduce import reduce_replicates
from swarmsim.reduction import BLOCK, stats_frame
from swarmsim.scenario import load_scenario
from swarmsim.sweep import sweep_scenario
from swarmsim.sweep.spec import (
    MIN_TASKS,
    TASK_LEVEL_BYTES,
    TASK_WORK,
    VEHICLE_CHUNK,
    default_chunk,
    make_sweep,
)

#: Sizes a default chunk meets: replicates, points, steps x buffers (case 2-2: 300 x 12; a
#: cycle of 10^4 PPs: 300 x 2 x 10^4), generated over the range the sweeps use.
SIZES = [
    (r, p, c)
    for r in (1, 7, 64, 100, 1_100, 25_000, 10**6)
    for p in (1, 4, 35)
    for c in (1, 12, 3_600, 6_000_000, 10**9)
]


def test_a_reduced_default_chunk_cuts_whole_blocks_at_every_size():
    assert spec_module._BLOCK == BLOCK  # the spec's own copy of the reductions' block
    for r, p, c in SIZES:
        chunk = default_chunk("aggregate", True, r, p, c)
        assert chunk % 64 == 0 and chunk >= 64, (r, p, c, chunk)


def test_a_default_chunk_follows_the_work_and_the_memory_of_a_task():
    for r, p, c in SIZES:
        for reduce in (False, True):
            chunk = default_chunk("aggregate", reduce, r, p, c)
            floor = 64 if reduce else 1
            # never more work than TASK_WORK, nor fewer than MIN_TASKS tasks, beyond the floor
            assert chunk <= max(floor, TASK_WORK // c), (r, p, c, reduce)
            assert chunk <= max(floor, -(-r * p // MIN_TASKS)), (r, p, c, reduce)
            if not reduce:
                assert chunk == 1 or chunk * c * 8 <= TASK_LEVEL_BYTES, (r, p, c)
    # where nothing else binds, a task holds close to TASK_WORK buffer-steps (10^6
    # replicates: 8,333 in whole blocks, 8,320, then as even as blocks allow: 8,320 again)
    got = 3_600 * default_chunk("aggregate", True, 10**6, 4, 3_600)
    assert 0.98 * TASK_WORK < got <= TASK_WORK
    assert default_chunk("vehicle", False, 10**6, 4, 3_600) == VEHICLE_CHUNK


def test_a_sweep_file_without_chunk_gets_the_default_and_one_with_keeps_its_own():
    table = {"scenario": "paper/case-2-2", "replicates": 25_000, "reduce": True, "steps": 300}
    table["grid"] = {"control.gain": [0.7, 0.75, 0.8, 0.85]}
    spec = make_sweep(table, "default.toml")
    assert spec.chunk == default_chunk("aggregate", True, 25_000, 4, 300 * 12)
    # 3e7 / 3,600 buffer-steps = 8,333 replicates, 8,320 in whole blocks: 4 tasks per point,
    # made even: 25,000 / 4 = 6,250, 6,272 in whole blocks (3 x 6,272 + 6,184)
    assert spec.chunk == 6_272
    assert [count for _, count in spec.chunks()] == [6_272] * 3 + [6_184]
    assert make_sweep({**table, "chunk": 512}, "own.toml").chunk == 512


def test_reduced_point_equals_run_reduce_bit_for_bit(tmp_path):
    reps, seed, steps = 1100, 3, 30  # more than one default chunk, not a multiple of it
    res = sweep_scenario(
        "paper/case-2-2",
        {"control.gain": [0.75]},  # the scenario's own gain: the point is the scenario
        reps,
        seed,
        reduce=True,
        steps=steps,
        workers=1,
        out=tmp_path / "sweep",
    )
    assert res.ok
    swept = res.point(0).table("stats")
    stats, _, _ = reduce_replicates(load_scenario("paper/case-2-2"), reps, seed, steps)
    run = stats_frame(stats)
    for col in ("mean", "std", "q05", "q50", "q95"):
        assert np.array_equal(swept[col].to_numpy(), run[col].to_numpy()), col
