"""A sweep's pool starts early and its workers start with the aggregate kernels loaded
(issue 10, item 8: the sweep's throughput against one run's). The forkserver that
``swarmsim sweep`` starts first thing is the one its pool forks workers from; it loads the
kernels once (swarmsim.sweep.preload), on its one thread, and workers inherit them; a command
that ends, failed or not, leaves no forkserver behind. Each case runs in a fresh interpreter:
a process has one forkserver, which keeps the preload it was started with. The time saved is
measured by ``swarmsim bench --suite sweep``, never here."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

#: Prints, as JSON: the numba dispatchers with compiled code in a pool worker before it ran
#: anything, and those to which a real reduced chunk (a full streamed batch and a last
#: batch of fewer than ROW_LANES replicates) then added code, i.e. loaded it itself.
KERNELS_IN_A_WORKER = """
import gc, json, sys
from numba.core.registry import CPUDispatcher
from swarmsim.processes import process_pool

def loaded():
    return {f"{d.py_func.__module__}.{d.py_func.__qualname__}": len(d.overloads)
            for d in gc.get_objects() if isinstance(d, CPUDispatcher) and d.overloads}

def probe():
    from swarmsim.sweep.runner import _tasks
    from swarmsim.sweep.spec import make_sweep
    from swarmsim.sweep.tasks import run_task
    before = loaded()
    spec = make_sweep({"scenario": "paper/case-2-3", "replicates": 70, "steps": 30,
                       "reduce": True, "chunk": 70}, "<test>")
    out = run_task(_tasks(spec, spec.points[0], 1)[0])
    after = loaded()
    added = sorted(k for k in after if after[k] != before.get(k, 0))
    return sorted(before), added, out.metrics.shape[0]

if __name__ == "__main__":
    with process_pool(1, preload=json.loads(sys.argv[1])) as pool:
        print(json.dumps(pool.submit(probe).result()))
"""


def _in_a_worker(tmp_path, preload: list[str]) -> tuple[list[str], list[str], int]:
    script = tmp_path / "probe.py"
    script.write_text(KERNELS_IN_A_WORKER)
    done = subprocess.run(
        [sys.executable, str(script), json.dumps(preload)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return tuple(json.loads(done.stdout.strip().splitlines()[-1]))


def test_a_sweep_worker_starts_with_the_kernels_loaded(tmp_path):
    from swarmsim.processes import PRELOAD

    before, added, rows = _in_a_worker(tmp_path, PRELOAD)
    assert rows == 70
    assert {"run_block", "run_rows"} <= {name.rsplit(".", 1)[-1] for name in before}
    assert added == []  # the chunk found every kernel it called loaded


def test_the_probe_sees_a_worker_load_kernels_itself(tmp_path):
    """The check above can fail: a forkserver that only imports the tasks' module forks
    workers whose first chunk loads the step loops itself."""
    before, added, rows = _in_a_worker(tmp_path, ["__main__", "swarmsim.sweep.tasks"])
    assert rows == 70
    assert not any(name.endswith("run_block") for name in before)
    assert {"run_block", "run_rows"} <= {name.rsplit(".", 1)[-1] for name in added}


#: Prints, as JSON, after the body: what the body saw, whether a forkserver is still a child
#: of this process, and the exit status of the command.
COMMAND = """
import json, os, sys
import swarmsim.processes as sp

def forkservers():
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            status = open(f"/proc/{pid}/status").read()
            cmdline = open(f"/proc/{pid}/cmdline", "rb").read()
        except OSError:
            continue
        ppid = int(status.split("PPid:")[1].split()[0])
        if ppid == os.getpid() and b"multiprocessing.forkserver" in cmdline:
            found.append(int(pid))
    return found

seen = {}
start = sp.start_forkserver
def recording_start(preload=sp.PRELOAD):
    start(preload)
    seen.setdefault("pid", sp._forkserver_pid())
    seen.setdefault("preload", list(preload))
    seen.setdefault("sweep imported", "swarmsim.sweep" in sys.modules)
    seen.setdefault("vehicles imported", "swarmsim.vehicles.simulate" in sys.modules)
    seen.setdefault("pandas imported", "pandas" in sys.modules)
    seen.setdefault("pids", []).append(sp._forkserver_pid())

if __name__ == "__main__":  # the forkserver imports this file too (its preload's __main__)
    sp.start_forkserver = recording_start
    if sys.argv[1] == "no-stop":  # the control: the stop at the end left out
        sp._stop_forkserver = lambda: None
    from swarmsim.cli.main import main
    rc = main(sys.argv[2:])
    print(json.dumps({"rc": rc, **seen, "left": forkservers()}))
"""


def _command(tmp_path, *argv: str, stop: bool = True) -> dict:
    script = tmp_path / "command.py"
    script.write_text(COMMAND)
    done = subprocess.run(
        [sys.executable, str(script), "stop" if stop else "no-stop", *argv],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert done.stdout, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def _sweep_file(tmp_path, text: str) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return str(path)


GOOD = 'scenario = "paper/case-2-2"\nreplicates = 6\nsteps = 20\nseed = 1\nreduce = true\n'
GOOD += 'chunk = 3\n[grid]\n"control.gain" = [0.7, 0.75]\n'


def test_sweep_starts_the_forkserver_first_and_stops_it(tmp_path):
    got = _command(tmp_path, "sweep", _sweep_file(tmp_path, GOOD), "--workers", "2", "-q")
    assert got["rc"] == 0
    assert got["pid"] is not None
    assert got["sweep imported"] is False  # before the sweep's own imports
    assert got["left"] == []
    points = (tmp_path / "results" / "sweeps" / "s" / "points.csv").read_text()
    assert points.count("\n") == 3 and ",done" in points


@pytest.mark.parametrize("stop", [True, False])
def test_a_sweep_that_fails_after_the_early_start_leaves_no_forkserver(tmp_path, stop):
    """A bad sweep file fails the command (exit 2) while the forkserver it started is still
    importing; the forkserver is stopped at once. Without the stop (the control), it is
    still there when the command has returned: the check can fail."""
    bad = _sweep_file(tmp_path, 'scenario = "paper/case-2-2"\nreplicates = -1\n')
    got = _command(tmp_path, "sweep", bad, "--workers", "2", "-q", stop=stop)
    assert got["rc"] == 2
    assert got["pid"] is not None
    assert got["left"] == ([] if stop else [got["pid"]])


def test_a_sweep_on_one_worker_starts_no_forkserver(tmp_path):
    got = _command(tmp_path, "sweep", _sweep_file(tmp_path, GOOD), "--workers", "1", "-q")
    assert got["rc"] == 0
    assert "pid" not in got and got["left"] == []


VEHICLE_RUN = ("run", "vehicles/case-2-3-floor", "--model", "vehicle", "-R", "6", "--steps", "20")


def test_a_vehicle_run_on_two_workers_starts_the_pools_forkserver_first(tmp_path):
    """``swarmsim run --model vehicle --workers 2`` starts the forkserver before it imports
    pandas and the vehicle level (0.5-0.6 s of imports that its own then overlap), with the
    preload the pool asks for; the pool then forks its worker from that forkserver (no
    second one), which is stopped at the end."""
    from swarmsim.processes import VEHICLE_PRELOAD

    got = _command(tmp_path, *VEHICLE_RUN, "--workers", "2", "--out", "out")
    assert got["rc"] == 0
    assert got["vehicles imported"] is False and got["pandas imported"] is False
    assert got["preload"] == VEHICLE_PRELOAD
    assert len(got["pids"]) >= 2 and set(got["pids"]) == {got["pid"]}  # the pool's too
    assert got["left"] == []
    assert (tmp_path / "out" / "summary.json").is_file()


def test_a_vehicle_run_on_one_worker_starts_no_forkserver(tmp_path):
    got = _command(tmp_path, *VEHICLE_RUN, "--workers", "1", "--out", "out")
    assert got["rc"] == 0
    assert "pid" not in got and got["left"] == []


def test_the_vehicle_preload_names_the_module_of_the_pools_task():
    """The forkserver started early preloads what share_range would have asked for."""
    import swarmsim.vehicles.simulate as vs
    from swarmsim.processes import VEHICLE_PRELOAD

    assert ["__main__", vs._run_chunk.__module__] == VEHICLE_PRELOAD


def test_a_vehicle_run_refused_by_its_checks_leaves_no_forkserver(tmp_path):
    """The forkserver starts before the checks of the command line; one that fails them
    (more workers than CPUs) exits 2 and stops it."""
    got = _command(tmp_path, *VEHICLE_RUN, "--workers", "4096", "--out", "out")
    assert got["rc"] == 2
    assert got["pid"] is not None and got["left"] == []
    assert not (tmp_path / "out").exists()
