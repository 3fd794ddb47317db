"""What the forkserver of a sweep's pool loads before it forks a worker (it is the
forkserver's preload, :data:`swarmsim.processes.PRELOAD`; importing it anywhere else only
costs the time below).

Importing this module imports what a task needs (:mod:`swarmsim.sweep.tasks`, the aggregate
model, its streaming reductions, the vehicle level) and runs one tiny reduced chunk of the
aggregate model, so that the compiled kernels are in this process's memory: numba loads a
compiled function from its cache (or compiles it, the first time ever) when it is first
called, and that cost each worker's first task about 0.45 s of CPU (0.56 s against
0.10-0.17 s for the next ones, 2 workers, case 2-2). Compiled code survives fork: a worker
forked from the forkserver calls the kernels at once. With a cold cache the forkserver
compiles them once, where each worker compiled them before.

The chunk runs on this thread only (``threads=1``: no thread pool, and numba's threading
layer is not started): the forkserver forks its workers, and a fork keeps only the forking
thread, leaving any other thread's locks and state half-way in the child. The kernels
themselves start no threads (plain ``njit``, no ``parallel=True``:
:mod:`swarmsim.aggregate.kernel`).
"""

from __future__ import annotations

import swarmsim.sweep.tasks  # what a pool runs
import swarmsim.vehicles.simulate  # noqa: F401  (a vehicle sweep's tasks)
from swarmsim.aggregate.compiled import STREAM_BATCH
from swarmsim.reduction import stream_reduce
from swarmsim.scenario import load_scenario

__all__ = ["WARM_REPLICATES", "WARM_STEPS", "load_kernels"]

#: The chunk that loads the kernels: a full streamed batch (the blocked step loop) and one
#: replicate more (a batch of one: the loop over rows, which every chunk's last batch of
#: fewer than ``ROW_LANES`` replicates runs), a few steps each.
WARM_REPLICATES = STREAM_BATCH + 1
WARM_STEPS = 10


def load_kernels() -> None:
    """Load the aggregate model's compiled kernels (step loops, reductions, metrics) into
    this process by running :data:`WARM_REPLICATES` reduced replicates of case 2-2 on this
    thread (about 0.5 s of CPU with the cache warm)."""
    stream_reduce(load_scenario("paper/case-2-2"), 0, WARM_REPLICATES, 1, WARM_STEPS, threads=1)


load_kernels()
