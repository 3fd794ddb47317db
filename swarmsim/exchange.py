"""Swap two directories in one step: ``renameat2(RENAME_EXCHANGE)`` where the OS has it.

Putting a new results directory in place of an old one with two renames (old aside, new in)
leaves a moment in which neither is there; a process killed in it leaves ``--out`` missing.
Linux (3.15 and later, on ext4, xfs, btrfs, tmpfs and most local file systems) exchanges two
paths atomically. Elsewhere :func:`exchange` returns False and the caller falls back to two
renames, recording enough to recover (:mod:`swarmsim.results_dir`).
"""

from __future__ import annotations

import ctypes
import errno
import os
from collections.abc import Callable
from functools import cache

__all__ = ["exchange", "exchange_available"]

_AT_FDCWD = -100  # <fcntl.h>: paths relative to the working directory
_RENAME_EXCHANGE = 2  # <linux/fs.h>
#: errno values meaning "this system or file system cannot exchange": fall back, not fail.
_UNSUPPORTED = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EPERM}


@cache
def _renameat2() -> Callable[..., int] | None:
    """libc's ``renameat2`` (glibc 2.28+, musl 1.2.5+), or None."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


def exchange_available() -> bool:
    """Whether this process can call ``renameat2`` at all (a file system may still refuse)."""
    return _renameat2() is not None


def exchange(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Atomically swap the paths ``a`` and ``b`` (both must exist); True when done.

    False when the system or the file system has no atomic exchange (nothing was changed);
    any other failure raises :class:`OSError`.
    """
    fn = _renameat2()
    if fn is None:
        return False
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in _UNSUPPORTED:
        return False
    raise OSError(err, os.strerror(err), os.fspath(a), None, os.fspath(b))
