"""A pool worker of the vehicle level starts light: importing its task's module and
unpickling its task (scenario, configuration, design) loads neither pandas nor scipy, nor
does running a replicate. The second core of ``simulate_vehicles(workers=2)`` stays idle
until the worker has started, so every import there is paid on the run's clock (pandas and
scipy.sparse were 0.5-0.6 s of about 1 s).
"""

from __future__ import annotations

import pickle
import subprocess
import sys
from functools import partial

import numpy as np
import pytest

from swarmsim.scenario import load_scenario
from swarmsim.theory.design import design
from swarmsim.vehicles.config import VehicleConfig
from swarmsim.vehicles.simulate import _run_chunk

#: What the worker process does: the imports of share_range's preload for
#: simulate_vehicles (the task's module), the task from stdin, one replicate of it.
WORKER = """
import pickle, sys
import swarmsim.vehicles.simulate
task = pickle.loads(sys.stdin.buffer.read())
after_unpickling = sorted({m.split(".")[0] for m in sys.modules})
(run,) = task(0, 1)
assert run.levels.shape[0] == 301, run.levels.shape
after_running = sorted({m.split(".")[0] for m in sys.modules})
print(after_unpickling)
print(after_running)
"""
HEAVY = {"pandas", "scipy", "pyarrow", "matplotlib", "numba", "xarray", "tqdm"}


@pytest.mark.parametrize("name", ["paper/case-2-2", "examples/star-fork-join"])
def test_a_pickled_factory_leaves_its_matrices_out_and_builds_them_again(name):
    f = load_scenario(name).factory
    built = {name: getattr(f, name) for name in ("A_blocks", "A", "B", "BtB")}
    data = pickle.dumps(f)
    assert b"scipy" not in data
    g = pickle.loads(data)
    assert not {"A_blocks", "A", "B", "BtB"} & set(vars(g))
    for name in ("pp_ids", "routes", "h", "input_levels", "output_levels", "positions"):
        np.testing.assert_array_equal(getattr(g, name), getattr(f, name))
    assert g.name == f.name
    np.testing.assert_array_equal(g.A_blocks, built["A_blocks"])
    for name in ("A", "B", "BtB"):
        assert (getattr(g, name) != built[name]).nnz == 0
    assert g.shares_buffers() == f.shares_buffers()


def test_a_vehicle_worker_loads_neither_pandas_nor_scipy():
    sc = load_scenario("vehicles/case-2-3-floor")
    cfg = VehicleConfig.from_table(sc.vehicles, source=sc.source, factory=sc.factory)
    dsg = design(sc.factory, sc.control, sc.transport.delays, sc.transport.vehicles)
    assert sc.factory.B is not None  # the design built the matrices in this process
    task = partial(
        _run_chunk, sc, cfg, dsg, 1, 300, detail=frozenset(), delay_offset=0
    )  # as simulate_vehicles hands it to share_range
    done = subprocess.run(
        [sys.executable, "-c", WORKER],
        input=pickle.dumps(task),
        capture_output=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr.decode()[-3000:]
    unpickled, ran = (eval(line) for line in done.stdout.decode().strip().splitlines()[-2:])
    assert "simpy" in unpickled and "networkx" in unpickled  # the worker did import its task
    assert not HEAVY & set(unpickled), sorted(HEAVY & set(unpickled))
    assert not HEAVY & set(ran), sorted(HEAVY & set(ran))
