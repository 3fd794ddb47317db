"""Executors a sweep runs on: this process, a local process pool, or a Dask cluster.

Every one is a ``concurrent.futures.Executor``, so the sweep's code is the same on each.
Worker processes are started with forkserver (spawn where there is none), never fork: numba's
OpenMP threading layer aborts a forked child of a process that has already run a parallel
kernel ("fork() called from a process already using GNU OpenMP"). Each worker gets its share
of the cores for numba's threads, so that K workers do not run K x cores threads.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor

from swarmsim.errors import SwarmsimError

__all__ = [
    "DASK_INSTALL",
    "InlineExecutor",
    "cores",
    "dask_executor",
    "local_pool",
    "start_method",
]

DASK_INSTALL = "pip install 'swarmsim[dask]'"


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def start_method() -> str:
    """``forkserver`` where the platform has it, else ``spawn`` (never ``fork``)."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class InlineExecutor(Executor):
    """Runs each submitted call at once, in this process (``--workers 1``): no process
    start-up, and the kernel keeps all of numba's threads."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        fut: Future = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                raise
            fut.set_exception(exc)
        return fut


def _init_worker(threads: int) -> None:
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def local_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (forkserver/spawn), each with ``cores() // workers``
    numba threads (at least one)."""
    threads = max(1, cores() // workers)
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context(start_method()),
        initializer=_init_worker,
        initargs=(threads,),
    )


@contextlib.contextmanager
def dask_executor(address: str) -> Iterator[tuple[Executor, int]]:
    """``(executor, numba threads per task)`` on a Dask cluster: ``"local"`` starts a
    ``distributed.LocalCluster`` with one single-threaded worker process per core;
    otherwise ``address`` is a scheduler (``tcp://HOST:PORT``) whose workers run one task
    per thread, each with one numba thread."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SwarmsimError(
            f"--dask {address}: dask.distributed is not installed; install it with {DASK_INSTALL}"
        ) from None
    if address == "local":
        # no dashboard: it would take a port (and fail in CI where that port is busy)
        with (
            LocalCluster(
                n_workers=cores(), threads_per_worker=1, processes=True, dashboard_address=None
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client.get_executor(), 1
        return
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SwarmsimError(
            f"--dask {address}: cannot reach the Dask scheduler ({exc}); give its address as "
            "tcp://HOST:PORT, or 'local'"
        ) from None
    with client:
        yield client.get_executor(), 1
