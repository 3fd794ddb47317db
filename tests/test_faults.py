"""The fault suite: a real `swarmsim run` that replaces a good result is stopped or starved
(SIGINT, SIGTERM, SIGKILL at random points; a full disk; a file-size limit; a read-only
target; a second run into the same --out). Afterwards --out holds the earlier result byte
for byte, or the complete new one when the run got that far, and the next run succeeds.

The random points are drawn at a fixed seed from the part of the run that touches --out
(from the moment it holds the lock to its end), scaled by the duration of the same run in
this process. A few cases run by default; ``-m slow`` runs many more.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from swarmsim.cli.main import main

#: The command as a user runs it (a fresh interpreter: imports, signal handlers and all).
SWARMSIM = [sys.executable, "-m", "swarmsim.cli.main"]
#: The good result already on disk (small: a few kB).
GOOD = ["run", "paper/case-1", "-R", "3", "--steps", "20", "-q"]
#: The run that replaces it: long enough to be stopped while simulating or writing (12 MB).
NEW = ["run", "paper/case-2-3", "-R", "300", "--steps", "300", "--seed", "11", "-q"]
#: What the lock file of --out is called (beside it).
LOCK = ".{}.swarmsim-lock"
STOPS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143)}


def snapshot(d: Path) -> dict[str, bytes]:
    """Every file under ``d``, hidden ones included (relative path -> bytes)."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def same_result(a: dict[str, bytes], b: dict[str, bytes]) -> bool:
    """The same run's results: every file equal, summary.json but for its wall time."""
    if a.keys() != b.keys():
        return False
    for name in a:
        if name == "summary.json":
            sa, sb = json.loads(a[name]), json.loads(b[name])
            sa.pop("wall_s"), sb.pop("wall_s")
            if sa != sb:
                return False
        elif a[name] != b[name]:
            return False
    return True


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[dict[str, bytes], float]:
    """The complete result of NEW and how long it takes in this process (s)."""
    out = tmp_path_factory.mktemp("reference") / "r"
    assert main([*NEW, "--out", str(out)]) == 0  # compiles and caches the kernel first
    t0 = time.perf_counter()
    assert main([*NEW, "--out", str(out)]) == 0
    return snapshot(out), time.perf_counter() - t0


def good_result(tmp_path: Path) -> tuple[Path, dict[str, bytes]]:
    out = tmp_path / "r"
    assert main([*GOOD, "--out", str(out)]) == 0
    (out / "notes.txt").write_text("the user's notes")  # kept across every replacement
    return out, snapshot(out)


def start(out: Path, *, preexec=None, code: str | None = None) -> subprocess.Popen:
    """NEW into ``out`` in a fresh interpreter (``code``: run with patches applied first)."""
    argv = [sys.executable, "-c", code, *NEW] if code else [*SWARMSIM, *NEW]
    return subprocess.Popen(
        [*argv, "--out", str(out)], stderr=subprocess.PIPE, text=True, preexec_fn=preexec
    )


def wait_for_lock(proc: subprocess.Popen, out: Path, timeout: float = 180) -> bool:
    """True once the run holds --out; False if it ended first."""
    lock = out.parent / LOCK.format(out.name)
    deadline = time.monotonic() + timeout
    while not lock.exists():
        if proc.poll() is not None:
            return False
        assert time.monotonic() < deadline, "the run never took its lock"
        time.sleep(0.002)
    return True


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    _, err = proc.communicate(timeout=300)
    return proc.returncode, err


def next_run_succeeds(out: Path) -> None:
    assert main([*GOOD, "--seed", "2", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["seed"] == 2
    assert (out / "notes.txt").read_text() == "the user's notes"
    assert sorted(p.name for p in out.parent.iterdir()) == ["r"]  # nothing left beside it


def wait_for_staging(proc: subprocess.Popen, parent: Path) -> bool:
    """True once the run writes its results (its staging directory exists), False if it
    ended (or got past writing) first."""
    while not any(p.name.endswith(".partial") for p in parent.iterdir()):
        if proc.poll() is not None:
            return False
        time.sleep(0.001)
    return True


@contextlib.contextmanager
def frozen(proc: subprocess.Popen) -> Iterator[None]:
    """The run stopped (SIGSTOP) for the body, so that what the body sees of it (its lock, its
    staging directory) is still so when the body signals it; continued (SIGCONT) after."""
    proc.send_signal(signal.SIGSTOP)
    try:
        yield
    finally:
        proc.send_signal(signal.SIGCONT)


def stop_at_random(tmp_path, reference, name: str, seed: int, phase: str) -> str:
    """One case: NEW stopped by signal ``name`` at a random point of ``phase`` ("run":
    from its lock on, scaled by the whole run's duration; "writing": from its staging
    directory on, scaled by a quarter of it); returns what --out held afterwards."""
    new, t_ref = reference
    out, before = good_result(tmp_path)
    scale = 2.0 * t_ref if phase == "run" else 0.25 * t_ref
    delay = np.random.default_rng(seed).uniform(0.0, scale)
    proc = start(out)
    assert wait_for_lock(proc, out), "the run ended without taking the lock of --out"
    if phase == "writing":
        wait_for_staging(proc, tmp_path)
    time.sleep(delay)
    writing = sent = False
    if proc.poll() is None:
        with frozen(proc):
            writing = any(p.name.endswith(".partial") for p in tmp_path.iterdir())  # staging
            # Ctrl-C is the command's to answer while it runs: from its lock on, to its end
            # (main() lets go of --out, then the interpreter's teardown takes seconds on a
            # loaded machine, and a SIGINT there meets Python's default: exit -2). So SIGINT
            # goes only to a run that still holds --out; seen with the run stopped, it is
            # still so when the signal arrives. (SIGTERM is ignored after main(); SIGKILL
            # kills whenever it comes.)
            if name != "SIGINT" or (tmp_path / LOCK.format(out.name)).exists():
                proc.send_signal(signal.SIGKILL if name == "SIGKILL" else STOPS[name][0])
                sent = True
    code, err = finish(proc)
    after = snapshot(out)
    new_with_notes = {**new, "notes.txt": before["notes.txt"]}
    held = "earlier" if after == before else "new" if same_result(after, new_with_notes) else "?"
    assert held != "?", f"--out is neither result after {name} at {delay:.2f} s: {sorted(after)}"
    if code == 0:
        assert held == "new"
    elif name == "SIGKILL":
        assert code == -signal.SIGKILL
    else:
        assert code == STOPS[name][1], err
        assert err.strip().endswith("nothing half-written was left behind")
        assert err.count("\n") == 1 and "Traceback" not in err
        assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # staging removed
    next_run_succeeds(out)
    when = "while writing" if writing else "while simulating" if sent else "not sent: past --out"
    print(f"fault: {name} {delay:.3f} s into {phase} ({when}): exit {code}, held {held}")
    return held


@pytest.mark.parametrize(
    "name, phase", [("SIGINT", "run"), ("SIGTERM", "writing"), ("SIGKILL", "writing")]
)
def test_a_stopped_run_leaves_the_earlier_result_or_the_new_one(tmp_path, reference, name, phase):
    stop_at_random(tmp_path, reference, name, seed=len(name + phase), phase=phase)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("phase", ["run", "writing"])
@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM", "SIGKILL"])
def test_many_stops_at_random_points(tmp_path, reference, name, phase, seed):
    stop_at_random(tmp_path, reference, name, seed=100 + seed, phase=phase)


#: NEW with the one-step exchange unavailable, killed between the fallback's two renames.
KILLED_BETWEEN_RENAMES = """
import os, signal, sys
import swarmsim.results_dir as rd
rd.exchange = lambda a, b: False  # as on a system without renameat2
rename = os.rename
def cut(a, b):
    rename(a, b)
    if str(b).endswith(".old"):  # --out set aside, the new results not yet in place
        os.kill(os.getpid(), signal.SIGKILL)
os.rename = cut
from swarmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def test_a_run_killed_between_the_fallbacks_renames_is_undone_by_the_next(tmp_path, capsys):
    out, before = good_result(tmp_path)
    code, _ = finish(start(out, code=KILLED_BETWEEN_RENAMES))
    assert code == -signal.SIGKILL and not out.exists()  # the moment the exchange avoids
    (old,) = [p for p in tmp_path.iterdir() if p.name.endswith(".old")]
    assert snapshot(old) == before
    # the next run into --out puts the earlier result back first (here it is refused next:
    # too large for memory), and says so
    assert main(["run", "paper/case-1", "-R", "100000000", "--out", str(out)]) == 2
    assert snapshot(out) == before
    assert "restored the earlier results" in capsys.readouterr().err
    next_run_succeeds(out)


#: NEW stopped by SIGTERM just before the exchange: the exchange completes first.
TERMINATED_AT_THE_SWAP = """
import os, signal, sys
import swarmsim.results_dir as rd
exchange = rd.exchange
def late(a, b):
    os.kill(os.getpid(), signal.SIGTERM)
    return exchange(a, b)
rd.exchange = late
from swarmsim.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_signal_during_the_swap_waits_for_it(tmp_path, reference):
    out, before = good_result(tmp_path)
    code, err = finish(start(out, code=TERMINATED_AT_THE_SWAP))
    assert code == 143 and "terminated (SIGTERM)" in err
    assert same_result(snapshot(out), {**reference[0], "notes.txt": before["notes.txt"]})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    next_run_succeeds(out)


def test_a_second_run_into_the_same_out_is_refused_while_the_first_runs(tmp_path, reference):
    out, before = good_result(tmp_path)
    first = start(out)
    assert wait_for_lock(first, out)
    assert main([*GOOD, "--seed", "5", "--out", str(out)]) == 2  # refused, not queued
    code, err = finish(first)
    assert code == 0, err
    assert same_result(snapshot(out), {**reference[0], "notes.txt": before["notes.txt"]})
    next_run_succeeds(out)


def _file_size_limit(limit: int):
    def apply() -> None:  # in the child, before it starts: writes past `limit` get EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_a_file_too_large_is_one_line_and_the_earlier_result_stays(tmp_path):
    out, before = good_result(tmp_path)
    code, err = finish(start(out, preexec=_file_size_limit(1 << 20)))  # 1 MiB, NEW writes 12
    assert code == 2 and err.count("\n") == 1, err
    assert "File too large" in err and "the earlier results are unchanged" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]
    next_run_succeeds(out)


def _mount_tmpfs(where: Path, size: str, *options: str) -> bool:
    where.mkdir()
    if os.geteuid() != 0:
        return False
    opts = ",".join([f"size={size}", *options])
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)]).returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs (skipped where this process may not mount one)."""
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "2m"):
        pytest.skip("no tmpfs: not root, or mounting is not allowed here")
    yield disk
    subprocess.run(["umount", "-l", str(disk)], check=False)


def test_a_full_disk_is_one_line_and_the_earlier_result_stays(small_disk, capsys):
    out, before = good_result(small_disk)
    capsys.readouterr()
    assert main([*NEW, "--out", str(out)]) == 2  # 12 MB onto 2 MiB
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in small_disk.iterdir()) == ["r"]  # the space is given back
    next_run_succeeds(out)


def test_a_read_only_target_is_one_line_and_the_earlier_result_stays(small_disk, capsys):
    out, before = good_result(small_disk)
    remount = ["mount", "-o", "remount,{}", str(small_disk)]
    subprocess.run([a.format("ro") for a in remount], check=True)
    try:
        capsys.readouterr()
        assert main([*GOOD, "--seed", "4", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Read-only file system" in err
        assert snapshot(out) == before
    finally:
        subprocess.run([a.format("rw") for a in remount], check=True)
    next_run_succeeds(out)
