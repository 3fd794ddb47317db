"""One writer per results directory: an advisory lock on a file beside it.

``fcntl.flock`` locks belong to an open file, so the kernel drops them when the process
holding them ends in any way (exit, exception, SIGKILL): a killed run never leaves a
directory locked. The lock file ``.NAME.swarmsim-lock`` is removed on release; an acquirer
that locked a file someone has just removed (it checks that the path still names the file it
locked) tries again, so two processes can never both believe they hold it.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # not POSIX: no locking (documented in docs/reliability.md)
    fcntl = None  # type: ignore[assignment]

__all__ = ["DirectoryLock", "LockHeld", "lock_path"]


class LockHeld(Exception):
    """Another process holds the lock; ``pid`` is the one it wrote (None if unreadable)."""

    def __init__(self, path: Path, pid: int | None) -> None:
        self.path, self.pid = path, pid
        super().__init__(f"{path}: held by process {pid if pid is not None else '?'}")


def lock_path(target: Path) -> Path:
    """The lock file of directory ``target`` (beside it: the directory itself is replaced)."""
    return target.parent / f".{target.name}.swarmsim-lock"


class DirectoryLock:
    """An exclusive, non-blocking lock on ``target`` (an absolute path, its parent existing)."""

    def __init__(self, target: Path) -> None:
        self.target = target
        self.path = lock_path(target)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock, or raise :class:`LockHeld`; OSError if the file cannot be made."""
        if self._fd is not None or fcntl is None:
            return
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                pid = _read_pid(fd)
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise LockHeld(self.path, pid) from None
                raise
            try:
                now = os.stat(self.path)
            except FileNotFoundError:
                now = None
            mine = os.fstat(fd)
            if now is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
                break
            os.close(fd)  # released and removed by its holder meanwhile: lock the new one
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd

    def release(self) -> None:
        """Remove the lock file, then let go of it (in that order: see the module docstring)."""
        if self._fd is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self._fd)
        self._fd = None


def _read_pid(fd: int) -> int | None:
    try:
        return int(os.pread(fd, 32, 0).decode().strip())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
