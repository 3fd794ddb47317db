"""Process pools never fork this process (swarmsim.processes), the vehicle level's pool runs
after the aggregate kernel has run in the same process, and share_range splits a range
between this process and a pool."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from functools import partial
from pathlib import Path
from threading import get_ident

import numpy as np
import pytest

from swarmsim.processes import HANDOVER_S, PRELOAD, process_pool, share_range, start_method


def test_pools_are_started_by_forkserver_or_spawn():
    assert start_method() in ("forkserver", "spawn")
    with process_pool(1) as pool:
        assert pool._mp_context.get_start_method() == start_method()
        assert pool.submit(sum, [1, 2]).result() == 3


def test_vehicle_pool_after_the_aggregate_kernel():
    """The sequence that aborted a fork-started pool (a compiled run, then a vehicle run on
    2 workers) completes, with the results of one worker."""
    from swarmsim.aggregate import simulate_aggregate
    from swarmsim.scenario import load_scenario
    from swarmsim.vehicles import simulate_vehicles

    simulate_aggregate(load_scenario("paper/case-2-2"), 64, 1, 20, threads=2)
    sc = load_scenario("paper/case-3-2")
    one = simulate_vehicles(sc, replicates=2, seed=3, steps=30, workers=1)
    two = simulate_vehicles(sc, replicates=2, seed=3, steps=30, workers=2)
    np.testing.assert_array_equal(one.levels, two.levels)
    assert not np.array_equal(two.levels[0], two.levels[1])


def _wait_for(marker: Path, seconds: float = 300.0) -> None:
    deadline = time.monotonic() + seconds
    while not marker.exists():
        if time.monotonic() > deadline:
            raise AssertionError(f"no pool worker started a range within {seconds} s")
        time.sleep(0.01)


def _squares(marker: str, parent: int, fail: int, a: int, n: int) -> tuple[int, list[int]]:
    """Items a .. a + n - 1 squared, with the pid that computed them. In a worker it marks
    that the pool has started; this process waits for that mark, so both take part."""
    if os.getpid() == parent:
        _wait_for(Path(marker))
    else:
        Path(marker).touch()
    if a <= fail < a + n:
        raise ValueError(f"item {fail}")
    return os.getpid(), [i * i for i in range(a, a + n)]


def _share(tmp_path, first: int, count: int, fail: int = -1) -> list[tuple]:
    calls = []
    task = partial(_squares, str(tmp_path / "started"), os.getpid(), fail)
    share_range(task, first, count, 2, lambda a, n, r: calls.append((a, n, r, get_ident())))
    return calls


def test_share_range_covers_the_range_once(tmp_path):
    calls = _share(tmp_path, 5, 120)
    ranges = sorted((a, n) for a, n, _, _ in calls)
    assert [a for a, _ in ranges] == [5 + sum(n for _, n in ranges[:k]) for k in range(len(ranges))]
    assert sum(n for _, n in ranges) == 120
    got = {a + k: v for a, _, (_, vals), _ in calls for k, v in enumerate(vals)}
    assert got == {i: i * i for i in range(5, 125)}
    assert {ident for *_, ident in calls} == {get_ident()}  # on_done on the calling thread
    here = [(a, n) for a, n, (pid, _), _ in calls if pid == os.getpid()]
    pool = [(a, n) for a, n, (pid, _), _ in calls if pid != os.getpid()]
    assert here and pool
    # this process takes single items from the end, the pool ranges from the front
    assert all(n == 1 for _, n in here)
    assert min(a for a, _ in here) > max(a for a, _ in pool)
    assert sorted(a for a, _ in here) == list(range(125 - len(here), 125))


def test_share_range_one_worker_runs_here():
    calls = []
    share_range(lambda a, n: list(range(a, a + n)), 3, 4, 1, lambda *c: calls.append(c))
    assert calls == [(3, 4, [3, 4, 5, 6])]


@pytest.mark.parametrize("where", ["pool", "here"])
def test_share_range_raises_a_task_error(tmp_path, where):
    # the pool starts at the front, this process at the end
    fail = 0 if where == "pool" else 59
    with pytest.raises(ValueError, match=f"item {fail}"):
        _share(tmp_path, 0, 60, fail=fail)


def _interval_here(fail: int, a: int, n: int) -> tuple[int, float]:
    """The pid and switch interval where items a .. a + n - 1 ran."""
    if a <= fail < a + n:
        raise ValueError(f"item {fail}")
    return os.getpid(), sys.getswitchinterval()


@pytest.mark.parametrize("fail", [-1, 39])
def test_share_range_hands_over_the_gil_promptly_and_restores_the_interval(fail):
    """While this process computes its own items beside the pool, the switch interval is
    HANDOVER_S (a pool's results cross only as fast as the reading thread gets the GIL);
    afterwards, also after an error, it is what it was. The workers keep their own."""
    before = sys.getswitchinterval()
    assert before > HANDOVER_S  # CPython's default, 5 ms
    seen = []
    try:
        share_range(partial(_interval_here, fail), 0, 40, 2, lambda a, n, r: seen.append(r))
    except ValueError:
        assert fail == 39  # the last item, taken here first
    else:
        assert fail == -1
        here = [s for pid, s in seen if pid == os.getpid()]
        assert here and all(s == pytest.approx(HANDOVER_S, rel=1e-3) for s in here)
        assert {s for pid, s in seen if pid != os.getpid()} <= {before}
    assert sys.getswitchinterval() == before


#: Prints, as JSON: the forkserver's pid while the body of forkserver_started runs, the
#: parents of two pool workers started in the body, whether it was gone after, and the
#: threads of the forkserver (from /proc) once it had forked a worker.
EARLY_START = """
import json, os, sys
from swarmsim.processes import _forkserver_pid, forkserver_started, process_pool

def wait_and_parent(seconds):
    import time
    time.sleep(seconds)  # both workers busy at once: two distinct processes
    return os.getpid(), os.getppid()

if __name__ == "__main__":
    with forkserver_started(json.loads(sys.argv[1])):
        pid = _forkserver_pid()
        with process_pool(2) as pool:
            workers = list(pool.map(wait_and_parent, [0.5, 0.5]))
            threads = len(os.listdir(f"/proc/{pid}/task"))
    try:
        os.kill(pid, 0)
        alive = True
    except ProcessLookupError:
        alive = False
    print(json.dumps({"pid": pid, "workers": workers, "threads": threads,
                      "after": _forkserver_pid(), "alive": alive}))
"""

#: The modules of the sweep's preload, imported without running its chunk.
IMPORTS_ONLY = [
    "__main__",
    "swarmsim.sweep.tasks",
    "swarmsim.vehicles.simulate",
    "swarmsim.reduction",
]


def _python(tmp_path, code: str, *args: str) -> str:
    script = tmp_path / "script.py"
    script.write_text(code)
    done = subprocess.run(
        [sys.executable, str(script), *args], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.strip().splitlines()[-1]


@pytest.mark.skipif(start_method() != "forkserver", reason="no forkserver here")
def test_the_forkserver_started_early_is_the_pools_and_is_stopped_after(tmp_path):
    got = json.loads(_python(tmp_path, EARLY_START, json.dumps(PRELOAD)))
    assert got["pid"] is not None
    assert len({pid for pid, _ in got["workers"]}) == 2
    assert {ppid for _, ppid in got["workers"]} == {got["pid"]}
    assert got["after"] is None and not got["alive"]  # stopped and reaped
    # loading the kernels started no thread in it: it has those its libraries start on
    # import (OpenBLAS', pyarrow's jemalloc), as a forkserver that imports the same modules
    imports_only = json.loads(_python(tmp_path, EARLY_START, json.dumps(IMPORTS_ONLY)))
    assert got["threads"] == imports_only["threads"]


def _modules_here(marker: str, parent: int, names: tuple[str, ...], a: int, n: int) -> tuple:
    """Where items a .. a + n - 1 ran, and which of ``names`` were imported there; this
    process waits for a pool worker's first range (as in _squares)."""
    if os.getpid() == parent:
        _wait_for(Path(marker))
    else:
        Path(marker).touch()
    return os.getpid() == parent, tuple(name in sys.modules for name in names)


@pytest.mark.skipif(start_method() != "forkserver", reason="no forkserver here")
def test_share_range_preloads_only_the_tasks_module(tmp_path):
    """A forkserver started by share_range imports the task's module (the vehicle level's,
    for simulate_vehicles), not the sweep's preload: the aggregate model, its kernels and
    numba would delay its first range by a second or more."""
    code = (
        "import os\n"
        "from functools import partial\n"
        "from swarmsim.processes import share_range\n"
        "import test_processes as tp\n"
        "if __name__ == '__main__':  # (the forkserver imports this file too)\n"
        "    import swarmsim.vehicles.simulate\n"
        "    names = ('numba', 'swarmsim.aggregate', 'swarmsim.vehicles.simulate')\n"
        "    seen = set()\n"
        f"    task = partial(tp._modules_here, {str(tmp_path / 'started')!r}, os.getpid(), names)\n"
        "    share_range(task, 0, 40, 2, lambda a, n, r: seen.add(r))\n"
        "    print(sorted(seen))\n"
    )
    script = tmp_path / "script.py"
    script.write_text(code)
    done = subprocess.run(
        [sys.executable, str(script)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), *sys.path])},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    # a worker forked by a forkserver with the sweep's preload would have all three
    assert done.stdout.strip().splitlines()[-1] == str(
        [(False, (False, False, False)), (True, (False, False, True))]
    )


#: A forkserver whose preload takes a while (``slow_preload`` sleeps in its import) gets a
#: SIGINT in the middle of it, as a terminal's Ctrl-C reaches the whole process group.
INTERRUPTED_PRELOAD = """
import os, signal, sys, time
from swarmsim.processes import _forkserver_pid, process_pool, start_forkserver
start_forkserver(["slow_preload"])
time.sleep(0.2)
pid = _forkserver_pid()
deadline = time.monotonic() + 60
while not os.path.exists(os.path.join(sys.argv[1], "importing")):  # inside the import now
    assert time.monotonic() < deadline
    time.sleep(0.01)
os.kill(pid, signal.SIGINT)
with process_pool(1, preload=["slow_preload"]) as pool:  # the same forkserver, still alive
    handler = pool.submit(signal.getsignal, signal.SIGINT).result(timeout=60)
print("worker handler:", getattr(handler, "__name__", handler))
"""


@pytest.mark.skipif(start_method() != "forkserver", reason="no forkserver here")
def test_a_ctrl_c_during_the_forkservers_preload_is_left_to_the_command(tmp_path):
    (tmp_path / "slow_preload.py").write_text(
        "import os, sys, time\n"
        "open(os.path.join(os.path.dirname(__file__), 'importing'), 'w').close()\n"
        "time.sleep(1.5)\n"
    )
    # on PYTHONPATH: a forkserver of Python 3.11 does not take this process's sys.path
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    done = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_PRELOAD, str(tmp_path)],
        capture_output=True, text=True, timeout=180, env=env,
    )  # fmt: skip
    # the forkserver went on with its imports (no traceback of them) and served the pool,
    # whose worker has Python's default handler, as without the hold
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
    assert "worker handler: default_int_handler" in done.stdout
