"""numba's on-disk cache serves every compiled function of the simulator to a new process.

A compiled function whose cache key changes from process to process (for instance one that
closes over a numba dispatcher, which pickles with an id drawn afresh in each process) is
compiled again in every process, seconds each time, and adds an entry to the cache file
every time: the step loop of the compensated case did so. This runs the same workload in
two fresh processes and asserts that the second one saves nothing to the cache.
"""

from __future__ import annotations

import os
import subprocess
import sys

WORKLOAD = """
from swarmsim.aggregate import simulate_aggregate, stream_aggregate
from swarmsim.cli.run_reduce import reduce_replicates
from swarmsim.scenario import load_scenario
from swarmsim.sweep.metrics import replicate_metrics

for name in ("paper/case-2-2", "paper/case-2-3", "paper/case-3-1"):
    sc = load_scenario(name)
    for reps in (4, 96):  # both step loops: fewer than ROW_LANES replicates, and more
        res = simulate_aggregate(sc, reps, 1, 12)
    replicate_metrics(sc, res.levels, res.mass_balance_error(), 0)
    stream_aggregate(sc, 70, 1, 12, on_batch=lambda first, levels, transit: None)
    reduce_replicates(sc, 70, 1, 12)
base = load_scenario("paper/case-2-2")
swarm = base.with_overrides({"transport.actuator": {"model": "swarm", "vehicles": 4}})
trip = base.with_overrides({"transport.delay": {"per": "trip", "min": 2, "max": 8}})
for sc in (swarm, trip):
    for reps in (4, 96):
        simulate_aggregate(sc, reps, 1, 12)
"""


def _run(debug: bool) -> str:
    env = dict(os.environ)
    if debug:
        env["NUMBA_DEBUG_CACHE"] = "1"
    out = subprocess.run(
        [sys.executable, "-c", WORKLOAD], capture_output=True, text=True, env=env, timeout=900
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout + out.stderr


def test_a_second_process_compiles_nothing():
    _run(debug=False)  # compiles (or loads) and saves what it must
    log = _run(debug=True)
    assert "[cache] index loaded" in log  # the debug output is there to be read
    saved = [line for line in log.splitlines() if "[cache] data saved" in line]
    assert not saved, "compiled again in a new process:\n" + "\n".join(saved)
