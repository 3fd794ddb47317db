"""The lock of a results directory (swarmsim.dirlock) and the one-step swap
(swarmsim.exchange)."""

from __future__ import annotations

import errno
import os

import pytest

from swarmsim.dirlock import DirectoryLock, LockHeld, lock_path
from swarmsim.exchange import exchange, exchange_available


def test_a_lock_is_exclusive_reentrant_in_nothing_and_removed_on_release(tmp_path):
    target = tmp_path / "r"
    a, b = DirectoryLock(target), DirectoryLock(target)
    a.acquire()
    assert lock_path(target).read_text().strip() == str(os.getpid())
    with pytest.raises(LockHeld) as held:  # another open file, even in this process
        b.acquire()
    assert held.value.pid == os.getpid()
    a.release()
    assert not lock_path(target).exists()
    b.acquire()  # free again
    assert b.held
    b.release()


def test_a_lock_file_removed_under_an_acquirer_is_not_trusted(tmp_path, monkeypatch):
    """The acquirer locked a file its holder then removed: it must lock the new file."""
    target = tmp_path / "r"
    path = lock_path(target)
    real_flock = __import__("fcntl").flock
    calls = {"n": 0}

    def flock_after_removal(fd, op):
        calls["n"] += 1
        if calls["n"] == 1:  # as if a holder released (removed the file) just before
            path.unlink()
        return real_flock(fd, op)

    monkeypatch.setattr("swarmsim.dirlock.fcntl.flock", flock_after_removal)
    lock = DirectoryLock(target)
    lock.acquire()
    assert calls["n"] == 2 and path.exists()
    assert os.fstat(lock._fd).st_ino == path.stat().st_ino
    lock.release()


@pytest.mark.skipif(not exchange_available(), reason="no renameat2 in this libc")
def test_exchange_swaps_two_directories_in_one_step(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x").write_text("in a")
    (b / "y").write_text("in b")
    assert exchange(a, b)
    assert os.listdir(a) == ["y"] and os.listdir(b) == ["x"]
    with pytest.raises(OSError) as missing:
        exchange(a, tmp_path / "absent")
    assert missing.value.errno == errno.ENOENT
