"""Process pools that are safe to start from any swarmsim process.

Workers are started with forkserver (spawn where there is none), never fork. A forked child
inherits its parent's threads' locks and runtimes half-way: numba's OpenMP threading layer,
for one, aborts a forked child of a process that has run a parallel region ("fork() called
from a process already using GNU OpenMP"). A forkserver is a fresh process that forks the
workers; it is told to import swarmsim's simulators first, so that each worker starts with
them loaded instead of importing them again (about a second each on a loaded machine).

:func:`share_range` runs a range of independent items on this process and a pool together:
this process computes from the first moment, while the pool's workers start.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import queue
import sys
import threading
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import TypeVar

__all__ = ["GUIDE", "PRELOAD", "cores", "process_pool", "share_range", "start_method"]

T = TypeVar("T")

#: Modules the forkserver imports before it forks workers (``__main__`` is its default). They
#: apply when this process starts the forkserver; one started earlier keeps what it had.
PRELOAD = ["__main__", "swarmsim.sweep.tasks", "swarmsim.aggregate", "swarmsim.vehicles.simulate"]


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def start_method() -> str:
    """``forkserver`` where the platform has it, else ``spawn`` (never ``fork``)."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


def process_pool(
    workers: int, initializer: Callable | None = None, initargs: tuple = ()
) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes started by :func:`start_method`."""
    ctx = multiprocessing.get_context(start_method())
    if ctx.get_start_method() == "forkserver":
        ctx.set_forkserver_preload(PRELOAD)
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=initializer, initargs=initargs
    )


#: A pool worker takes ``ceil(remaining / (GUIDE * workers))`` items at a time: long ranges
#: while much remains (few round trips), short ones at the end, so that all finish together.
GUIDE = 4
#: Ranges handed to each pool worker ahead: the next one is already in its pipe when it
#: finishes one, since this process, busy in its own items, hands out work only when it
#: gets the GIL (the switch interval is 5 ms, a hand-over takes several).
_AHEAD = 2
#: Switch interval (s) while :func:`share_range` runs, instead of CPython's 5 ms. A pool
#: worker's result reaches this process through a pipe that a helper thread here reads in
#: pieces, and the helper needs the GIL for each piece, which this process's thread, busy in
#: its own Python items, hands over only every switch interval. With 5 ms, 4 MB of results
#: (90 vehicle-level replicates) took 2.4 s to cross, during which the worker, blocked in
#: its write, computed nothing: 2 workers ran 1.3x as fast as 1. At 0.1 ms the hand-over is
#: prompt (1.9x) and the switches, made only while another thread waits, cost nothing seen.
HANDOVER_S = 1e-4
_END = object()


def share_range(
    task: Callable[[int, int], T],
    first: int,
    count: int,
    workers: int,
    on_done: Callable[[int, int, T], None],
) -> None:
    """Run ``task(a, n)`` on consecutive ranges ``a .. a + n - 1`` that cover ``first ..
    first + count - 1`` once, on this process and a pool of ``workers - 1`` processes.

    ``on_done(a, n, result)`` is called on this thread for every range, in the order they
    finish. This process takes one item at a time from the end of the range and starts at
    once; the pool, started by a thread beside it (its start, the forkserver's imports
    included, takes a second or more), takes ranges from the front (:data:`GUIDE`). Which
    ranges there are and where each runs depends on timing: ``task`` must give item ``i``
    the same result in any range (every replicate its own random streams). ``task`` must
    pickle (a module-level function, or a :func:`functools.partial` of one).

    An error in a range stops the distribution: the ranges already running finish, then it
    is raised here (the first one seen).
    """
    if count <= 0:
        return
    if workers <= 1:
        on_done(first, count, task(first, count))
        return
    lock = threading.Lock()
    span = [first, first + count]  # the items no one has taken yet
    per_take = GUIDE * workers

    def take(front: bool) -> tuple[int, int] | None:
        with lock:
            lo, hi = span
            if lo >= hi:
                return None
            if not front:
                span[1] = hi - 1
                return hi - 1, 1
            n = math.ceil((hi - lo) / per_take)
            span[0] = lo + n
            return lo, n

    def stop() -> None:
        with lock:
            span[0] = span[1]

    finished: queue.SimpleQueue = queue.SimpleQueue()

    def feed() -> None:
        try:
            with process_pool(workers - 1) as pool:
                # start a worker first (this waits for the forkserver's imports) and only then
                # take items: those taken meanwhile by this process need no pool
                pool.submit(int).result()
                running: dict = {}
                while True:
                    while len(running) < _AHEAD * (workers - 1):
                        got = take(front=True)
                        if got is None:
                            break
                        running[pool.submit(task, *got)] = got
                    if not running:
                        break
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        finished.put((*running.pop(fut), fut.result()))
        except BaseException as exc:  # handed to the caller's thread, raised there
            stop()
            finished.put(exc)
        finally:
            finished.put(_END)

    previous_interval = sys.getswitchinterval()
    sys.setswitchinterval(min(previous_interval, HANDOVER_S))
    feeder = threading.Thread(target=feed, name="swarmsim-share-range", daemon=True)
    feeder.start()
    ended = False

    def drain(block: bool) -> None:
        nonlocal ended
        while not ended:
            try:
                item = finished.get(block=block)
            except queue.Empty:
                return
            if item is _END:
                ended = True
            elif isinstance(item, BaseException):
                raise item
            else:
                on_done(*item)

    try:
        while (got := take(front=False)) is not None:
            on_done(*got, task(*got))
            drain(block=False)
        drain(block=True)
    except BaseException:
        stop()
        feeder.join()
        raise
    finally:
        sys.setswitchinterval(previous_interval)
