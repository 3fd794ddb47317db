"""A recorder process forked before a run, which imports rerun while the run is simulated.

Importing rerun takes about half a second (hundreds of generated modules), as long as a
vehicle-level run of 1,000 vehicles over 300 steps simulates. ``swarmsim run --rerun``
therefore forks a recorder before it simulates: the child imports :mod:`swarmsim.recording`
on another core while the parent simulates, then makes the one recording it is asked for
and sends back its result or its exception. Threads would not help: an import holds the
GIL, as does the simulation.

A fork is made only where it is safe and pays: on Linux (macOS has ``fork`` too, but its
system libraries are not fork-safe, which is why Python defaults to ``spawn`` there),
the process runs a single Python thread (a fork copies only the calling thread, so a lock
held by another thread would stay locked in the child for good), rerun is not imported yet
(its native threads do not survive a fork, and there would be nothing left to gain) and
more than one CPU is available to it. Otherwise :func:`start_recorder` returns None and the
caller records in its own process; the recording is the same either way. The check sees
Python threads only: at the fork the process also has native threads, numpy's BLAS pool and
pyarrow's jemalloc background thread (5-6 in all, read from ``/proc/self/task``); both
libraries register ``pthread_atfork`` handlers that leave their locks usable in the child
(a forked recording is compared with an in-process one, entity by entity, in the tests).

The child never outlives what it serves: it ignores Ctrl-C (which reaches the whole process
group; the parent handles it), leaves when its parent closes it, is stopped at once when
the parent leaves its ``with`` block on an exception (Ctrl-C included), and on Linux is sent
SIGTERM by the kernel when the parent dies (``PR_SET_PDEATHSIG``). SIGTERM makes it raise
SystemExit, so a recording it was writing is removed by :func:`swarmsim.io.atomic_path`
rather than left half-written or finished after the user gave up on it.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any, TypeVar

__all__ = ["RecorderEnded", "RecorderProcess", "can_fork_recorder", "start_recorder"]

T = TypeVar("T")

#: Seconds :meth:`RecorderProcess.close` waits for the child to leave before killing it.
CLOSE_TIMEOUT_S = 5.0

#: ``prctl`` option: the signal the kernel sends this process when its parent dies (Linux).
_PR_SET_PDEATHSIG = 1


class RecorderEnded(RuntimeError):
    """The recorder process ended without replying (killed, e.g. by the OOM killer)."""


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


def can_fork_recorder() -> bool:
    """True when a recorder process may be forked from this process (module docstring)."""
    return (
        sys.platform.startswith("linux")
        and "fork" in mp.get_all_start_methods()
        and threading.active_count() == 1
        and "rerun" not in sys.modules
        and _usable_cpus() > 1
    )


class RecorderProcess:
    """A forked child that runs one function call at a time for its parent.

    The child has every module its parent had at the fork, plus :mod:`swarmsim.recording`,
    which it imports at once. :meth:`call` sends a function (pickled by reference, so any
    module-level function of a module loaded in the parent) and its arguments, and returns
    what it returns or raises what it raised. Use it as a context manager, or call
    :meth:`close`; a parent that dies takes the child with it (module docstring).
    """

    def __init__(self, process: mp.process.BaseProcess, conn: Connection) -> None:
        self._process, self._conn = process, conn
        self._pending = False  # a call submitted whose result has not been read

    @property
    def pid(self) -> int | None:
        return self._process.pid

    def call(self, fn: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
        """``fn(*args, **kwargs)`` run in the child; blocks until it returns or raises."""
        self.submit(fn, *args, **kwargs)
        return self.result()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> None:
        """Start ``fn(*args, **kwargs)`` in the child and return at once; :meth:`result`
        waits for it. One call at a time."""
        if self._pending:
            raise RuntimeError("the recorder process is busy: call result() first")
        try:
            self._conn.send((fn, args, kwargs))
        except (BrokenPipeError, ConnectionResetError):
            self._ended()
        self._pending = True

    def result(self) -> Any:
        """What the submitted call returned; raises what it raised."""
        if not self._pending:
            raise RuntimeError("nothing was submitted to the recorder process")
        self._pending = False
        try:
            reply = self._conn.recv_bytes()
        except (EOFError, BrokenPipeError, ConnectionResetError):
            self._ended()
        try:
            status, payload = pickle.loads(reply)
        except Exception as exc:  # e.g. an exception whose __init__ takes other arguments
            raise RuntimeError(f"the recorder process's reply could not be read: {exc!r}") from None
        if status == "ok":
            return payload
        if status == "error":
            raise payload
        raise RuntimeError(f"the recorder process failed:\n{payload}")

    def _ended(self) -> None:
        self._process.join(CLOSE_TIMEOUT_S)  # its pipe closes a moment before it is reaped
        code = self._process.exitcode
        raise RecorderEnded(f"the recorder process ended unexpectedly (exit code {code})") from None

    def close(self, wait: bool = True) -> None:
        """Tell the child to leave and wait for it; with ``wait=False`` stop it at once
        (SIGTERM: whatever it was doing is abandoned and its partial file removed). Killed
        if it has not left after ``CLOSE_TIMEOUT_S``; always reaped."""
        if self._process.is_alive():
            if wait:
                with contextlib.suppress(OSError):  # BrokenPipeError: it has just gone
                    self._conn.send(None)
            else:
                self._process.terminate()
            self._process.join(CLOSE_TIMEOUT_S)
            if self._process.is_alive():
                self._process.kill()
        self._process.join()
        self._conn.close()

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        # On an error or Ctrl-C the child's work is not wanted: do not wait for it to finish.
        self.close(wait=exc_type is None)


def start_recorder() -> RecorderProcess | None:
    """Fork a :class:`RecorderProcess`, or None where :func:`can_fork_recorder` says no."""
    if not can_fork_recorder():
        return None
    # Whatever the parent has buffered but not written would be written twice otherwise:
    # the child flushes its copy of the buffers when it ends. (multiprocessing's fork
    # flushes them too, in Python 3.11; this does not depend on that.)
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    ctx = mp.get_context("fork")
    parent_end, child_end = ctx.Pipe(duplex=True)
    process = ctx.Process(target=_serve, args=(child_end, parent_end, os.getpid()), daemon=True)
    process.start()
    child_end.close()
    return RecorderProcess(process, parent_end)


def _leave(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)  # unwinds: finally blocks run, partial files are removed


def _die_with_parent(parent_pid: int) -> None:
    """Ask the kernel for SIGTERM when the parent dies (Linux; best effort elsewhere)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != parent_pid:  # it died before the request was made
        raise SystemExit(128 + signal.SIGTERM)


def _serve(conn: Connection, parent_end: Connection, parent_pid: int) -> None:
    """The child: import the recording layer, then run calls until told to leave."""
    parent_end.close()  # so that the parent's death reads as EOF here
    # Ctrl-C reaches the whole process group; the parent handles it and closes the child.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _leave)
    _die_with_parent(parent_pid)
    failed: BaseException | None = None
    try:
        import swarmsim.recording.directory  # noqa: F401  (rerun: why this process exists)
    except Exception as exc:  # reported on the first call, where the parent can raise it
        failed = exc
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args, kwargs = job
        try:
            if failed is not None:
                raise failed
            data = _dumps(("ok", fn(*args, **kwargs)))
        except Exception as exc:
            # checked both ways: an exception that pickles may still not unpickle
            data = _dumps(("error", exc), check=True, detail=traceback.format_exc())
        try:
            conn.send_bytes(data)
        except OSError:  # BrokenPipeError: the parent has gone, nobody to tell
            return


def _dumps(reply: tuple[str, Any], check: bool = False, detail: str = "") -> bytes:
    """``reply`` pickled; a ``("crash", traceback)`` reply instead if it does not pickle
    (or, with ``check``, does not unpickle)."""
    try:
        data = pickle.dumps(reply)
        if check:
            pickle.loads(data)
    except Exception:
        return pickle.dumps(("crash", detail + traceback.format_exc()))
    return data
