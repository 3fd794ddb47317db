"""Run a sweep: (point, chunk of replicates) tasks on an executor, points written as they end.

Results do not depend on the executor, the number of workers or the order in which tasks
end: each task computes fixed replicates of one point (their random streams come from the
replicate index, :mod:`swarmsim.rng`), and a point is assembled from its chunks in replicate
order. A point whose task fails is reported with its overrides and the others go on; a
point already in the output directory is not run again (resume).
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from swarmsim.sweep import executors as ex
from swarmsim.sweep.overrides import split_key
from swarmsim.sweep.spec import Point, SweepSpec
from swarmsim.sweep.store import SweepStore
from swarmsim.sweep.tasks import ChunkOutput, Task, run_task

if TYPE_CHECKING:
    from swarmsim.reduction import LevelStats, StatsAccumulator

# The merging and the points' rows (swarmsim.reduction, swarmsim.sweep.metrics: numba and
# scipy.stats) are imported where they are used, in this process only: the pool's forkserver
# preloads this package (swarmsim.processes.PRELOAD), and every import at the top of this
# module lengthens its start, which every worker waits for.

__all__ = ["open_executor", "run_sweep"]


@contextmanager
def open_executor(workers: int | None = None, dask: str | None = None) -> Iterator[tuple]:
    """``(executor, numba threads per task)``: Dask when ``dask`` is given, this process for
    ``workers == 1``, else a local pool of ``workers`` processes (default: one per core)."""
    if dask is not None:
        with ex.dask_executor(dask) as pair:
            yield pair
        return
    workers = ex.cores() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers = {workers}: must be >= 1")
    if workers == 1:
        yield ex.InlineExecutor(), None
        return
    pool = ex.local_pool(workers)
    try:
        yield pool, max(1, ex.cores() // workers)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _base_value(table: dict, key: str) -> Any:
    """The base scenario's value at the dotted ``key`` (None when the file leaves it out)."""
    node: Any = table
    for name, index in split_key(key):
        if not isinstance(node, dict) or name not in node:
            return None
        node = node[name]
        if index is not None:
            if not isinstance(node, list) or not 1 <= index <= len(node):
                return None
            node = node[index - 1]
    return node


def _key_values(spec: SweepSpec, point: Point) -> dict[str, Any]:
    return {
        k: point.overrides[k] if k in point.overrides else _base_value(spec.base_table, k)
        for k in spec.keys
    }


def _tasks(spec: SweepSpec, point: Point, threads: int | None) -> list[Task]:
    from swarmsim.reduction import BLOCK

    chunks = spec.chunks()
    before = np.cumsum([0] + [-(-count // BLOCK) for _, count in chunks[:-1]])
    return [
        Task(
            point=point.index,
            chunk=c,
            table=point.table,
            source=point.scenario.source,
            model=spec.model,
            seed=spec.run_seed(point),
            steps=spec.run_steps(point),
            first=first,
            count=count,
            detail=tuple(k for k in spec.detail if first <= k < first + count),
            mode=spec.mode,
            fleet=spec.fleet,
            reduce=spec.reduce,
            threads=threads,
            blocks_before=int(before[c]),
        )
        for c, (first, count) in enumerate(chunks)
    ]


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    executor: Executor | None = None,
    *,
    workers: int | None = None,
    dask: str | None = None,
    threads: int | None = None,
    progress: bool = False,
):
    """Run ``spec`` into the directory ``out`` and return its
    :class:`~swarmsim.sweep.result.SweepResult`.

    ``executor``: any ``concurrent.futures.Executor`` (e.g. a Dask ``Client.get_executor()``);
    ``threads`` then sets numba's threads in each task (default: leave them). Without one,
    :func:`open_executor` makes one from ``workers`` / ``dask``. Finished points already in
    ``out`` are kept and not run again. ``progress``: a tqdm bar on stderr.
    """
    from swarmsim.sweep.result import SweepResult

    store = SweepStore(out, spec)
    store.check()  # before starting workers
    with ExitStack() as stack:
        # the executor first: a scheduler that cannot be reached leaves no directory behind
        if executor is None:
            executor, threads = stack.enter_context(open_executor(workers, dask))
        store.open()
        stack.callback(store.close)
        states = _run(spec, store, executor, threads, progress)
        rows = []
        for p in spec.points:
            if states[p.index]["state"] == "done":
                rows.append(store.point_row(p.index))
            else:
                rows.append({"point": p.index, **_key_values(spec, p), **states[p.index]})
        frame = store.write_points_table(rows)
        store.write_manifest(states)
    return SweepResult(Path(out), spec, frame)


def _run(
    spec: SweepSpec,
    store: SweepStore,
    executor: Executor,
    threads: int | None,
    progress: bool,
) -> dict[int, dict[str, Any]]:
    states = {
        p.index: {"state": "done" if store.is_done(p.index) else "pending"} for p in spec.points
    }
    store.write_manifest(states)
    todo = [p for p in spec.points if states[p.index]["state"] != "done"]
    n_chunks = len(spec.chunks())
    from tqdm import tqdm

    from swarmsim.reduction import StatsAccumulator

    bar = tqdm(
        total=len(todo) * spec.replicates,
        desc=f"sweep {Path(spec.source).stem}",
        unit="replicate",
        file=sys.stderr,
        disable=not progress,
        leave=False,
    )
    bar.set_postfix_str(f"points {len(spec.points) - len(todo)}/{len(spec.points)}")
    futures: dict[Future, tuple[int, int]] = {}
    by_point: dict[int, list[Future]] = {}
    # what the points' rows need (scipy.stats, 0.9 s of CPU), imported before the first
    # submit: a process pool's first submit returns only once its workers have started (the
    # forkserver's imports and kernels, a second or two), so this import runs beside those
    # on the other core. Placed after the submits (until session 8), it ran beside the
    # pool's first tasks and took a core from them: their tasks took 0.30-0.39 s, not 0.22.
    import swarmsim.sweep.metrics  # noqa: F401

    # the tasks in point order, submitted so that points end (and free memory) in that
    # order: all at once to a pool or a cluster (which queue them), one at a time to this
    # process (InlineExecutor runs a task when it is submitted: submitted all at once, every
    # point would be computed and held before the first was written, then written in the
    # order of a set of finished futures)
    queue = iter([(p.index, task) for p in todo for task in _tasks(spec, p, threads)])
    window = 1 if isinstance(executor, ex.InlineExecutor) else None
    arrived: dict[int, dict[int, ChunkOutput]] = {}
    accs: dict[int, StatsAccumulator] = {}

    def submit_more() -> None:
        for index, task in queue:
            if states[index]["state"] == "failed":  # a task of this point failed already
                continue
            fut = executor.submit(run_task, task)
            futures[fut] = (index, task.chunk)
            by_point.setdefault(index, []).append(fut)
            if window is not None and len(futures) >= window:
                return

    def receive(fut: Future) -> None:
        index, chunk = futures.pop(fut)
        if states[index]["state"] == "failed":
            return
        point = spec.points[index]
        try:
            got = fut.result()
            if spec.reduce:  # merged at once (in chunk order): chunks' stats are not kept
                accs.setdefault(index, StatsAccumulator()).add(chunk, got.stats)
                got.stats = None
            arrived.setdefault(index, {})[chunk] = got
            bar.update(got.metrics.shape[0])
            if len(arrived[index]) < n_chunks:
                return
            chunks = arrived.pop(index)
            stats = accs.pop(index).result() if spec.reduce else None
            _finish_point(spec, store, point, [chunks[c] for c in range(n_chunks)], stats)
            states[index] = {"state": "done"}
        except Exception as exc:  # the point fails; the others go on
            arrived.pop(index, None)
            accs.pop(index, None)
            for other in by_point[index]:
                other.cancel()
            states[index] = {
                "state": "failed",
                "error": f"{type(exc).__name__}: {exc}",
            }
            if progress:
                bar.write(
                    f"swarmsim sweep: point {index} ({_describe(point.overrides)}) failed: "
                    f"{type(exc).__name__}: {exc}",
                    file=sys.stderr,
                )
        store.write_manifest(states)
        done = sum(s["state"] == "done" for s in states.values())
        bar.set_postfix_str(f"points {done}/{len(spec.points)}")

    try:
        submit_more()
        while futures:
            finished, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in sorted(finished, key=futures.__getitem__):  # in (point, chunk) order
                receive(fut)
            submit_more()
    finally:
        for fut in futures:
            fut.cancel()
        bar.close()
    return states


def _describe(overrides: dict[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in overrides.items()) or "no overrides"


def _finish_point(
    spec: SweepSpec,
    store: SweepStore,
    point: Point,
    outs: list[ChunkOutput],
    stats: LevelStats | None = None,
) -> None:
    """Assemble a point from its chunks (in replicate order) and write its directory."""
    from swarmsim.reduction import stats_frame
    from swarmsim.sweep.metrics import ensemble_row

    scenario = point.scenario
    metrics = pd.concat([o.metrics for o in outs], ignore_index=True)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "source": scenario.source,
        "model": spec.model,
        "replicates": spec.replicates,
        "seed": spec.run_seed(point),
        "steps": spec.run_steps(point),
        "point": point.index,
        "overrides": point.overrides,
        "design": outs[0].design.to_dict(),
    }
    if spec.reduce:
        tables: dict[str, Any] = {"stats": stats_frame(stats)}
        summary.update(
            {
                "reduced": True,
                "mass_balance_max_error": float(metrics["mass_balance_error"].max()),
                "quantile_error": stats.error_statement(),
            }
        )
    else:
        result = _combine(spec, point, outs)
        tables = getattr(result, "batched_tables", result.tables)()
        # wall times differ from run to run; a sweep's outputs do not
        summary.update({k: v for k, v in result.summary().items() if "wall" not in k})
    row = {
        "point": point.index,
        **_key_values(spec, point),
        **ensemble_row(metrics),
        # the design's verdict on the stability condition, so a map can draw where it holds
        "design_verdict": summary["design"]["verdict"],
        "design_margin": summary["design"]["margin"],
        "delta_min": summary["design"]["delta_min"],
        "state": "done",
    }
    store.write_point(point, summary, tables, metrics, row)


def _combine(spec: SweepSpec, point: Point, outs: list[ChunkOutput]):
    """The run result of all of a point's replicates from its chunks' results."""
    parts = [o.result for o in outs]
    wall = float(sum(o.wall_s for o in outs))
    if spec.model == "aggregate":
        from swarmsim.aggregate.result import AggregateResult

        return AggregateResult(
            scenario=point.scenario,
            design=parts[0].design,
            seed=parts[0].seed,
            levels=np.concatenate([r.levels for r in parts]),
            in_transit=np.concatenate([r.in_transit for r in parts]),
            detail=tuple(k for r in parts for k in r.detail),
            u_c=np.concatenate([r.u_c for r in parts]),
            u_a=np.concatenate([r.u_a for r in parts]),
            route_delays=point.scenario.transport.delays.copy(),
            wall_s=wall,
            backend=parts[0].backend,
        )
    from swarmsim.vehicles.result import VehicleResult

    return VehicleResult(
        scenario=point.scenario,
        config=parts[0].config,
        design=parts[0].design,
        seed=parts[0].seed,
        steps=parts[0].steps,
        levels=np.concatenate([r.levels for r in parts]),
        in_transit=np.concatenate([r.in_transit for r in parts]),
        external=np.concatenate([r.external for r in parts]),
        runs=[run for r in parts for run in r.runs],
        fleet_requested=parts[0].fleet_requested,
        wall_s=wall,
    )
