"""A reduced sweep's point with the default chunk gives the same statistics, to the bit, as
``swarmsim run --reduce`` of the point's scenario (issue 10, item 3: a point's results are
those of the run). Means and standard deviations are merged over blocks of 64 replicates in
a fixed tree, so a chunk that is not a multiple of 64 cuts blocks differently and changes
them in the last bits; the default chunk must be one."""

from __future__ import annotations

import numpy as np

from swarmsim.cli.run_reduce import reduce_replicates
from swarmsim.reduction import stats_frame
from swarmsim.scenario import load_scenario
from swarmsim.sweep import sweep_scenario
from swarmsim.sweep.spec import DEFAULT_CHUNK


def test_default_chunk_cuts_whole_blocks():
    assert DEFAULT_CHUNK["aggregate"] % 64 == 0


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
