"""The compiled backend of the aggregate model: batches of replicates on worker threads, each
batch's uniforms drawn into a small buffer and stepped by the numba loop of
:mod:`swarmsim.aggregate.kernel` (which releases the GIL), one batch after another.

Why batches on threads rather than one parallel kernel over every replicate: the draws
(NumPy's PCG64 numbers, compiled in :mod:`swarmsim.aggregate.draws`, which releases the GIL:
no Generator object per replicate) then run on every core as well, a batch's uniforms stay
in the cache between being drawn and being read (drawing all replicates' uniforms first meant
writing and reading 72 MB of fresh memory at R = 10^4), and
the threads, not the caller, touch the output first, so its pages are faulted in on every
core at once.

Two ways to run the batches: :func:`simulate_compiled` writes them into one ``(R, T+1, 2N)``
output; :func:`stream_compiled` steps each batch into a batch-local buffer of its thread and
hands it to a callback (the streaming reductions), so no whole-run output exists.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from swarmsim.aggregate.draws import fill_uniform_f32, pcg64_seeded

__all__ = [
    "BATCH_REPLICATES",
    "PROGRESS_UPDATES",
    "STREAM_BATCH",
    "UNIFORM_BYTES",
    "simulate_compiled",
    "stream_compiled",
]

#: A long run with a progress callback reports up to this many times, once per at least
#: WORK_PER_UPDATE buffer-steps (a short run reports once per batch).
PROGRESS_UPDATES = 20
WORK_PER_UPDATE = 5_000_000
#: Replicates drawn and stepped together by one thread (fewer when that would leave a thread
#: idle: at least CHUNKS_PER_THREAD batches per thread where there are enough replicates).
BATCH_REPLICATES = 64
CHUNKS_PER_THREAD = 4
#: Replicates per batch of a streamed run: fixed (not shaped by the thread count), so that
#: the batches a callback sees are the same on any number of threads.
STREAM_BATCH = 64
#: A batch's uniforms (float32) take at most this many bytes, so that they are still in the
#: cache when the step loop reads them; longer runs draw in blocks of steps.
UNIFORM_BYTES = 2**20


def _batches(replicates: int, threads: int) -> list[tuple[int, int]]:
    """Consecutive ``(first, end)`` ranges of at most BATCH_REPLICATES replicates."""
    size = max(1, min(BATCH_REPLICATES, replicates // (threads * CHUNKS_PER_THREAD)))
    return [(a, min(replicates, a + size)) for a in range(0, replicates, size)]


def thread_count(threads: int | None, replicates: int) -> int:
    """Worker threads: ``threads`` or numba's thread count (which sweep workers set to their
    share of the cores), at most one per replicate, at least one."""
    return max(1, min(replicates, numba.get_num_threads() if threads is None else int(threads)))


class _Batches:
    """What every batch of a run shares (the plan's tables in the kernel's form), and the
    stepping of one batch into the output views given."""

    def __init__(
        self,
        kern,
        scenario,
        batch: int,
        replicates: int,
        progress: Callable[[int], None] | None,
    ) -> None:
        f = scenario.factory
        self.kern, self.h = kern, f.h
        n, m, steps = kern.n, kern.m, kern.steps
        self.x0i, self.x0o = f.x0[0::2].copy(), f.x0[1::2].copy()
        d0 = kern.disturbances.get(0)
        if d0 is not None:
            self.x0i += d0[0][:, 0]
            self.x0o += d0[1][:, 0]
        self.hist_len = max(kern.hist_len, 1)
        dist_steps = sorted(kern.disturbances)
        self.dist_row = np.full(steps + 2, -1, dtype=np.int64)
        self.dist_i = np.zeros((max(1, len(dist_steps)), n))
        self.dist_o = np.zeros_like(self.dist_i)
        for k, st in enumerate(dist_steps):
            if st <= steps:
                self.dist_row[st] = k
            self.dist_i[k] = kern.disturbances[st][0][:, 0]
            self.dist_o[k] = kern.disturbances[st][1][:, 0]
        self.gain, self.delta = kern.gain[:, 0].copy(), kern.delta[:, 0].copy()
        self.flow_i, self.flow_o = kern.flow_in[:, 0].copy(), kern.flow_out[:, 0].copy()
        self.block = max(1, min(steps, UNIFORM_BYTES // (4 * m * batch))) if steps else 1
        # With a progress bar, a long run's blocks are stepped through in slices so that the
        # bar moves during a run of one batch and one block (a single long replicate).
        self.step = self.block
        self.progress = progress
        if progress is not None and steps:
            slices = min(PROGRESS_UPDATES, max(1, replicates * 2 * n * steps // WORK_PER_UPDATE))
            self.step = max(1, -(-steps // slices))
        self.lock = threading.Lock()
        from swarmsim.aggregate import kernel as kmod  # as in run()

        self.tables = kmod.StepTables(
            kern.src, kern.dst, kern.delays, kern.trip_delays, self.h, self.gain, self.delta,
            kern.norm_kind, kern.theta_max, kern.vehicles, self.flow_i, self.flow_o,
            self.dist_row, self.dist_i, self.dist_o, kern.compensated, kern.comp_coef,
            kern.nominal_delays,
        )  # fmt: skip

    def run(self, seeds, a, levels, transit_out, detail_row, u_c, u_a) -> None:
        """Step one batch, replicates ``a .. a + b - 1`` of ``seeds`` (a
        :class:`~swarmsim.rng.ReplicateSeeds`, numbered from 0), from x(0) to x(T), writing
        ``levels`` (b, T+1, 2N) and ``transit_out`` (b, T+1), every element.

        The actuator's uniforms are drawn by :mod:`swarmsim.aggregate.draws` (NumPy's PCG64
        numbers, no Generator object, the GIL released); only the trip delays, when the
        scenario has them, still draw through NumPy Generators, made here per batch."""
        from swarmsim.aggregate import kernel as kmod

        kern = self.kern
        n, m, steps = kern.n, kern.m, kern.steps
        count = levels.shape[0]
        if steps == 0:
            levels[:, 0, 0::2] = self.x0i
            levels[:, 0, 1::2] = self.x0o
            transit_out[:, 0] = 0.0
            return
        block = self.block
        # the batch's replicates innermost (see swarmsim.aggregate.kernel), or outermost for
        # a batch of a few (its run_rows)
        rows = count < kmod.ROW_LANES
        step_loop = kmod.run_rows if rows else kmod.run_block
        if rows:
            xi = np.repeat(self.x0i[None], count, axis=0)
            xo = np.repeat(self.x0o[None], count, axis=0)
            ring = np.zeros((count, kern.ring_len, n))
            hist_i = np.zeros((count, n, self.hist_len))
        else:
            xi = np.repeat(self.x0i[:, None], count, axis=1)
            xo = np.repeat(self.x0o[:, None], count, axis=1)
            ring = np.zeros((kern.ring_len, n, count))
            hist_i = np.zeros((n, self.hist_len, count))
        transit = np.zeros(count)
        hist_o = np.zeros_like(hist_i)
        state = kmod.StepState(xi, xo, ring, transit, hist_i, hist_o)
        out = kmod.StepRecords(levels, transit_out, detail_row, u_c, u_a)
        uni = np.empty((count, block, m), dtype=np.float32)
        actuator = pcg64_seeded(seeds.stream_states("actuator", a, count))
        delay = seeds.generators("delay", a, count) if kern.trip_delays else None
        dly = (
            np.empty((count, block, m), dtype=np.int64)
            if kern.trip_delays
            else np.zeros((1, 1, 1), dtype=np.int64)
        )
        for t in range(0, steps, block):
            nb = min(block, steps - t)
            fill_uniform_f32(actuator, uni, nb)
            if delay is not None:
                for j in range(count):
                    dly[j, :nb] = kern.delay_law.draw(delay[j], (nb, m))
            for b0 in range(0, nb, self.step):
                b1 = min(nb, b0 + self.step)
                step_loop(t, b0, b1, state, uni, dly, self.tables, out)
                if self.progress is not None:
                    with self.lock:  # the callback (a progress bar) is not known to be thread-safe
                        self.progress((b1 - b0) * count)


def _run_all(work: Callable, items: list, threads: int) -> None:
    """``work(item)`` for every item, on ``threads`` threads; the first error ends the run
    (Executor.map cancels the items not started) and is raised here."""
    if threads == 1:
        for item in items:
            work(item)
    else:
        with ThreadPoolExecutor(threads) as pool:
            for _ in pool.map(work, items):
                pass


def simulate_compiled(kern, scenario, seeds, replicates, detail, u_c, u_a, progress, threads=None):
    """Compiled backend: :func:`swarmsim.aggregate.kernel.run_block` over batches of replicates
    on ``threads`` threads (default numba's thread count, which sweep workers set to their
    share of the cores).

    ``seeds``: the :class:`~swarmsim.rng.ReplicateSeeds` of the chunk's replicates (numbered
    from 0). Each batch seeds its draws on its thread: the actuator's compiled generators
    (:mod:`swarmsim.aggregate.draws`), and NumPy Generators only for a stream that still
    needs them (trip delays), so no per-replicate Python work holds the GIL otherwise.
    """
    n, steps, r = kern.n, kern.steps, int(replicates)
    threads = thread_count(threads, r)
    batches = _batches(r, threads)
    run = _Batches(kern, scenario, batches[0][1] - batches[0][0], r, progress)
    # the threads write every element (row 0 included): no zeroing pass over fresh memory
    levels = np.empty((r, steps + 1, 2 * n))
    transit_out = np.empty((r, steps + 1))
    detail_row = np.full(r, -1, dtype=np.int64)
    for j, k in enumerate(detail):
        detail_row[k] = j

    def run_batch(bounds: tuple[int, int]) -> None:
        a, b = bounds
        run.run(seeds, a, levels[a:b], transit_out[a:b], detail_row[a:b], u_c, u_a)

    _run_all(run_batch, batches, threads)
    return levels, transit_out


def stream_compiled(
    kern,
    scenario,
    seeds,
    first: int,
    replicates: int,
    on_batch: Callable[[int, np.ndarray, np.ndarray], object],
    progress: Callable[[int], None] | None,
    threads: int | None = None,
) -> None:
    """Replicates ``first .. first + replicates - 1`` in consecutive batches of STREAM_BATCH
    (the last one shorter) on ``threads`` threads; each batch is stepped into its thread's
    buffers and handed to ``on_batch(first_of_batch, levels, transit)`` on that thread.

    ``seeds``: the :class:`~swarmsim.rng.ReplicateSeeds` of replicates ``first ..
    first + replicates - 1`` (its own numbering from 0), drawn from per batch on its thread as
    in :func:`simulate_compiled`.
    """
    n, m, steps = kern.n, kern.m, kern.steps
    if replicates <= 0:
        return
    threads = thread_count(threads, -(-replicates // STREAM_BATCH))
    batches = [
        (a, min(first + replicates, a + STREAM_BATCH))
        for a in range(first, first + replicates, STREAM_BATCH)
    ]
    run = _Batches(kern, scenario, min(STREAM_BATCH, replicates), replicates, progress)
    local = threading.local()
    no_detail = np.full(STREAM_BATCH, -1, dtype=np.int64)
    no_signals = np.zeros((0, max(steps, 1), m))

    def run_batch(bounds: tuple[int, int]) -> None:
        a, b = bounds
        count = b - a
        if getattr(local, "levels", None) is None:  # this thread's buffers, reused per batch
            local.levels = np.empty((STREAM_BATCH, steps + 1, 2 * n))
            local.transit = np.empty((STREAM_BATCH, steps + 1))
        levels, transit = local.levels[:count], local.transit[:count]
        run.run(seeds, a - first, levels, transit, no_detail[:count], no_signals, no_signals)
        on_batch(a, levels, transit)

    _run_all(run_batch, batches, threads)
