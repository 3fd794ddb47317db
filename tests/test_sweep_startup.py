"""What a sweep imports before its first task runs (issue 10, item 8: a sweep's throughput
against one run's). The pool's forkserver imports :data:`swarmsim.processes.PRELOAD` (and
loads the kernels) before any worker starts, and the parent imports the sweep before it
submits a task, so both stay free of what only the parent needs later (scipy.stats for the
points' confidence intervals). The time itself is measured by ``swarmsim bench --suite sweep``,
never here."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarmsim.processes import PRELOAD


def _imported(modules: list[str], probe: str) -> bool:
    """Whether importing ``modules`` in a fresh interpreter imports ``probe``."""
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}:\n"
        "    importlib.import_module(m)\n"
        f"print({probe!r} in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1] == "True"


@pytest.mark.parametrize(
    "modules",
    [
        [m for m in PRELOAD if m != "__main__"],  # the forkserver, before it forks a worker
        ["swarmsim.sweep"],  # the parent, before it starts the pool
    ],
)
def test_the_pool_start_does_not_wait_for_scipy_stats(modules):
    assert not _imported(modules, "scipy.stats")


def test_the_probe_sees_scipy_stats():
    """The check above can fail: the points' rows need scipy.stats, and import it."""
    assert _imported(["swarmsim.sweep", "swarmsim.estimates"], "scipy.stats")


def test_a_reduced_task_imports_no_scipy_stats():
    """A worker's first reduced task (streamed statistics and metrics) needs no scipy.stats:
    only this process's points table does."""
    code = (
        "import sys\n"
        "from swarmsim.sweep.runner import _tasks\n"
        "from swarmsim.sweep.tasks import run_task\n"
        "from swarmsim.sweep.spec import make_sweep\n"
        "spec = make_sweep({'scenario': 'paper/case-2-2', 'replicates': 3, 'steps': 5,"
        " 'reduce': True}, '<test>')\n"
        "out = run_task(_tasks(spec, spec.points[0], 1)[0])\n"
        "print(out.metrics.shape[0], 'scipy.stats' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["3", "False"]


#: A sweep on an executor that notes, at each submit, whether the sweep's process has
#: imported what the points' rows need, and runs the task at once: it prints whether every
#: submit came after that import, and how many points were done.
IMPORT_BEFORE_SUBMIT = """
import sys
from concurrent.futures import Executor, Future
from swarmsim.sweep import make_sweep, run_sweep

class Noting(Executor):
    def __init__(self):
        self.seen = []
    def submit(self, fn, /, *args):
        self.seen.append("swarmsim.sweep.metrics" in sys.modules)
        fut = Future()
        fut.set_result(fn(*args))
        return fut

spec = make_sweep({"scenario": "paper/case-2-2", "replicates": 4, "steps": 5, "reduce": True},
                  "<test>")
ex = Noting()
res = run_sweep(spec, sys.argv[1], executor=ex)
print(len(ex.seen) > 0 and all(ex.seen), int((res.points["state"] == "done").sum()))
"""


def test_the_points_rows_imports_come_before_the_first_submit(tmp_path):
    """The sweep's process imports scipy.stats (for the points' intervals, 0.9 s of CPU)
    before it submits its first task: a process pool's first submit waits for the pool's
    workers to start, so the import runs beside the forkserver's, not beside the first
    tasks, where it would take a core from the workers."""
    done = subprocess.run(
        [sys.executable, "-c", IMPORT_BEFORE_SUBMIT, str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["True", "1"]
