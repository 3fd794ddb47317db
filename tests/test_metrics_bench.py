"""Speed of the per-replicate metrics (bench): issue 10 item 8's reduced runs include them.

Target: every metric of ``replicate_metrics`` (mass balance included) of a 1000-replicate
chunk of case 2-2 (T = 300, 2N = 12) in at most 10 ms on one core, computed as a streaming
run does (blocks of 64 replicates). Measured as CPU time of the calling thread (the compiled
code runs on it), median of rounds, so that other processes on a loaded machine count less.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from swarmsim.aggregate import simulate_aggregate
from swarmsim.metrics import MetricSpec
from swarmsim.scenario import load_scenario

TARGET_S = 0.010
BLOCK = 64


@pytest.mark.bench
def test_metrics_of_a_chunk_of_case_2_2_within_10_ms():
    sc = load_scenario("paper/case-2-2")
    res = simulate_aggregate(sc, 1000, seed=1, detail=())
    lv, tr = res.levels, res.in_transit
    assert lv.shape == (1000, 301, 12)
    spec = MetricSpec.for_scenario(sc, sc.steps)
    out = spec.empty(1000)

    def chunk() -> None:
        for a in range(0, 1000, BLOCK):
            spec.compute(lv[a : a + BLOCK], tr[a : a + BLOCK], out[a : a + BLOCK])

    chunk()  # compiled (or loaded from the cache) outside the timing
    times = []
    for _ in range(15):
        t0 = time.thread_time()
        chunk()
        times.append(time.thread_time() - t0)
    median = float(np.median(times))
    print(f"metrics of 1000 replicates, case 2-2: {median * 1e3:.2f} ms CPU (median of 15)")
    assert (out[:, -1] < 1e-9).all()  # the mass balance holds: real levels were measured
    assert median <= TARGET_S, f"{median * 1e3:.2f} ms > {TARGET_S * 1e3:.0f} ms"
