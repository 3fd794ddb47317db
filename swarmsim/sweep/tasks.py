"""The unit of work of a sweep: one chunk of replicates of one point.

:func:`run_task` is a module-level function of plain picklable arguments, so that any
``concurrent.futures.Executor`` can run it: a local process pool started with
spawn/forkserver, a Dask ``Client.get_executor()``, or this process.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from swarmsim.scenario import parse_scenario

__all__ = ["ChunkOutput", "Task", "run_task"]


@dataclass(frozen=True)
class Task:
    """Replicates ``first .. first + count - 1`` of point ``point``.

    ``table`` is the point's scenario table (overrides applied, validated when the sweep was
    loaded); ``threads`` the numba threads the task may use (its worker's share of the cores;
    None leaves numba's setting). ``blocks_before``: the reduction's blocks
    (:data:`swarmsim.reduction.BLOCK` replicates) of the point's chunks before this one,
    where a reduced task's blocks stand in the point's merge tree.
    """

    point: int
    chunk: int
    table: dict[str, Any] = field(repr=False)
    source: str
    model: str
    seed: int
    steps: int
    first: int
    count: int
    detail: tuple[int, ...]
    mode: str | None = None
    fleet: int | None = None
    reduce: bool = False
    threads: int | None = None
    blocks_before: int = 0


@dataclass
class ChunkOutput:
    """What a task sends back: per-replicate metrics always; the chunk's run result (levels
    and tables) unless the sweep reduces, its streaming statistics if it does."""

    point: int
    chunk: int
    first: int
    metrics: pd.DataFrame
    design: Any = None
    result: Any = None
    stats: Any = None
    wall_s: float = 0.0


def _set_threads(threads: int | None) -> None:
    if threads is None:
        return
    import numba

    numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))


def run_task(task: Task) -> ChunkOutput:
    """Simulate the task's replicates and return their metrics and results."""
    t0 = time.perf_counter()
    _set_threads(task.threads)
    scenario = parse_scenario(task.table, task.source)
    if task.model == "aggregate" and task.reduce:
        from swarmsim.reduction import stream_reduce

        # streamed: statistics and metrics batch by batch, no chunk of trajectories held
        stats, metrics, design = stream_reduce(
            scenario, task.first, task.count, task.seed, task.steps
        )
        # merged here as far as the tree allows: the result crosses to another process
        stats = stats.premerged(task.blocks_before)
        out = ChunkOutput(task.point, task.chunk, task.first, metrics, design=design, stats=stats)
        out.wall_s = time.perf_counter() - t0
        return out
    # here, not above: a reduced task's worker then imports no scipy.stats (which
    # swarmsim.sweep.metrics brings for the points' intervals: 0.7 s of CPU, loaded machine)
    from swarmsim.sweep.metrics import replicate_metrics

    if task.model == "aggregate":
        from swarmsim.aggregate import simulate_aggregate

        result = simulate_aggregate(
            scenario,
            task.count,
            task.seed,
            task.steps,
            detail=task.detail,
            first_replicate=task.first,
        )
        balance = result.mass_balance_error()
    else:
        from swarmsim.vehicles import VehicleConfig, simulate_vehicles

        config = VehicleConfig.from_table(
            scenario.vehicles, source=scenario.source, factory=scenario.factory
        )
        result = simulate_vehicles(
            scenario,
            replicates=task.count,
            seed=task.seed,
            steps=task.steps,
            config=config,
            mode=task.mode,
            fleet=task.fleet,
            detail=task.detail,
            first_replicate=task.first,
        )
        balance = result.ledger_error()
    metrics = replicate_metrics(scenario, result.levels, balance, task.first)
    out = ChunkOutput(task.point, task.chunk, task.first, metrics, design=result.design)
    if task.reduce:
        from swarmsim.reduction import reduce_levels

        out.stats = reduce_levels(np.asarray(result.levels)).premerged(task.blocks_before)
    else:
        # the scenario object is rebuilt by the receiver: it need not travel back
        result.scenario = None
        out.result = result
    out.wall_s = time.perf_counter() - t0
    return out
