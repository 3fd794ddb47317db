"""Process pools that are safe to start from any swarmsim process.

Workers are started with forkserver (spawn where there is none), never fork. A forked child
inherits its parent's threads' locks and runtimes half-way: numba's OpenMP threading layer,
for one, aborts a forked child of a process that has run a parallel region ("fork() called
from a process already using GNU OpenMP"). A forkserver is a fresh process that forks the
workers; it is told to import what the pool will run first (its preload), so that each
worker starts with it loaded instead of importing it again (about a second each on a loaded
machine). A sweep's forkserver also loads the aggregate model's compiled kernels
(:mod:`swarmsim.sweep.preload`), which its workers then inherit.

:func:`forkserver_started` starts the forkserver at once, so that its imports run beside the
caller's own (a command that will use a pool calls it first thing), and stops it after.

:func:`share_range` runs a range of independent items on this process and a pool together:
this process computes from the first moment, while the pool's workers start.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import multiprocessing.forkserver
import os
import queue
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import TypeVar

__all__ = [
    "GUIDE",
    "PRELOAD",
    "VEHICLE_PRELOAD",
    "cores",
    "forkserver_started",
    "process_pool",
    "share_range",
    "start_forkserver",
    "start_method",
]

T = TypeVar("T")

#: What a sweep's forkserver imports before it forks workers (``__main__`` is multiprocessing's
#: default): the tasks' modules and the aggregate kernels, loaded (:mod:`swarmsim.sweep.preload`).
#: A preload applies when this process starts the forkserver; one started earlier keeps its own.
PRELOAD = ["__main__", "swarmsim.sweep.preload"]
#: Imported by every forkserver started here before and after its preload: SIGINT ignored
#: while it imports (a terminal's Ctrl-C reaches it too), then the default handler back.
#: What the forkserver of a vehicle-level pool imports (:func:`share_range`'s default for
#: :func:`swarmsim.vehicles.simulate_vehicles`'s task): named here, in a module that imports
#: little, so that a command can start that forkserver before it imports the vehicle level.
VEHICLE_PRELOAD = ["__main__", "swarmsim.vehicles.simulate"]
HOLD_INTERRUPTS = "swarmsim.forkserver.hold"
RELEASE_INTERRUPTS = "swarmsim.forkserver.release"


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def start_method() -> str:
    """``forkserver`` where the platform has it, else ``spawn`` (never ``fork``)."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


def _forkserver_pid() -> int | None:
    # multiprocessing keeps the running forkserver's pid here (CPython 3.8-3.13); it has no
    # public way to ask for it, or to stop the forkserver
    return getattr(multiprocessing.forkserver._forkserver, "_forkserver_pid", None)


def start_forkserver(preload: Sequence[str] = PRELOAD) -> None:
    """Start the forkserver now, told to import ``preload`` (module names) before it forks
    any worker; nothing if one runs already (it keeps its preload) or there is no
    forkserver. It returns at once: the forkserver imports while this process goes on, and
    the first worker it is asked for waits for the end of those imports."""
    if start_method() != "forkserver":
        return
    # a Ctrl-C during the preload is the command's to answer, not the forkserver's to print
    # (swarmsim.forkserver); the "__main__" entry is imported before the others anyway
    held = [HOLD_INTERRUPTS, *preload, RELEASE_INTERRUPTS]
    multiprocessing.forkserver.set_forkserver_preload(held)
    multiprocessing.forkserver.ensure_running()


def _stop_forkserver() -> None:
    """Stop the forkserver at once, even in the middle of its imports (which, with numba's
    cache cold, compile kernels for a minute); its workers have ended before."""
    pid = _forkserver_pid()
    if pid is None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
    # closes this process's end of its "alive" pipe, reaps it, forgets it (the next pool
    # starts a new one)
    multiprocessing.forkserver._forkserver._stop()


@contextlib.contextmanager
def forkserver_started(preload: Sequence[str] = PRELOAD) -> Iterator[None]:
    """The body runs with the forkserver started (:func:`start_forkserver`); if it was
    started here, it is stopped at the end (the pools the body used are shut down by then).

    A command that will run a pool enters this first: the forkserver's imports (a second
    or two) then overlap the command's own instead of following them. Stopped at the end
    (also after an error, or when no pool ran): otherwise, a forkserver still in its
    imports when the command ends would go on alone until they finish (it notices that
    this process has gone only afterwards).
    """
    before = _forkserver_pid()
    start_forkserver(preload)
    try:
        yield
    finally:
        if before is None and _forkserver_pid() is not None:
            _stop_forkserver()


def process_pool(
    workers: int,
    initializer: Callable | None = None,
    initargs: tuple = (),
    preload: Sequence[str] = PRELOAD,
) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` processes started by :func:`start_method`;
    a forkserver that this starts imports ``preload`` first (:func:`start_forkserver`)."""
    ctx = multiprocessing.get_context(start_method())
    start_forkserver(preload)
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
    preload: Sequence[str] | None = None,
) -> None:
    """Run ``task(a, n)`` on consecutive ranges ``a .. a + n - 1`` that cover ``first ..
    first + count - 1`` once, on this process and a pool of ``workers - 1`` processes.

    ``on_done(a, n, result)`` is called on this thread for every range, in the order they
    finish. This process takes one item at a time from the end of the range and starts at
    once; the pool, started by a thread beside it (its start, the forkserver's imports
    included, takes a second or more), takes ranges from the front (:data:`GUIDE`). Which
    ranges there are and where each runs depends on timing: ``task`` must give item ``i``
    the same result in any range (every replicate its own random streams). ``task`` must
    pickle (a module-level function, or a :func:`functools.partial` of one). A forkserver
    started for the pool imports ``preload`` (default: ``__main__`` and the module that
    defines ``task``, or the function of the partial, and only that).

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

    if preload is None:
        preload = ["__main__", getattr(task, "func", task).__module__]
    finished: queue.SimpleQueue = queue.SimpleQueue()

    def feed() -> None:
        try:
            with process_pool(workers - 1, preload=preload) as pool:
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
