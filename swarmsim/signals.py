"""SIGTERM handled as Ctrl-C is, and signals held back while results are put in place.

``kill PID`` (SIGTERM, what ``timeout``, batch schedulers and service managers send) by
default ends Python at once: no ``finally`` runs, staging directories stay behind. With
:func:`raise_on_sigterm` it raises :class:`Terminated`, a :class:`KeyboardInterrupt`, so every
cleanup that handles Ctrl-C handles it too and the command exits 143 (128 + SIGTERM).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "deferred", "exit_status", "raise_on_sigterm", "received"]

#: The signals a user or a scheduler sends to stop a run (SIGKILL cannot be caught).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(KeyboardInterrupt):
    """The process received SIGTERM (``signum``)."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        self.signum = signum
        super().__init__(f"received {signal.Signals(signum).name}")


#: Stop signals the handlers of :func:`raise_on_sigterm` have received, in order.
_RECEIVED: list[int] = []


def _terminate(signum: int, frame) -> None:
    _RECEIVED.append(signum)
    raise Terminated(signum)


def _interrupt(signum: int, frame) -> None:
    _RECEIVED.append(signum)
    raise KeyboardInterrupt  # what Python's own SIGINT handler does


def raise_on_sigterm() -> None:
    """From now on SIGTERM raises :class:`Terminated` in the main thread (only from there:
    Python lets only the main thread install handlers; elsewhere nothing changes), and both
    stop signals are remembered (:func:`received`). SIGINT keeps Python's behaviour (it
    raises KeyboardInterrupt); its handler is replaced only where it is Python's default."""
    _RECEIVED.clear()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _interrupt)


def received() -> int | None:
    """The first stop signal received since :func:`raise_on_sigterm`, or None.

    A KeyboardInterrupt raised while a C extension initializes can come out as another error
    (seen: a Ctrl-C during the import of ``_ssl`` by pyarrow gave ``TypeError: expected a
    message argument``); a command stopped that way was stopped all the same."""
    return _RECEIVED[0] if _RECEIVED else None


def exit_status(exc: KeyboardInterrupt) -> int:
    """The shell's status for a process stopped by ``exc``: 128 + the signal (130 for Ctrl-C)."""
    return 128 + getattr(exc, "signum", signal.SIGINT)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back for the body, then act on the first that came.

    For short steps that must not stop half-way (renames that put results in place): the
    body runs to its end, and a signal received meanwhile then has its usual effect (the
    handler that was in place is called, or the default action taken). Python runs signal
    handlers in the main thread only, so the Python-level handlers are swapped (a blocked
    signal mask would not do: another thread could take the signal). In other threads this
    is a no-op.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame) -> None:
        pending.append(signum)

    previous = {s: signal.signal(s, hold) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            first = pending[0]
            handler = previous[first]
            if callable(handler):
                handler(first, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(first)
