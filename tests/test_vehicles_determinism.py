"""The same scenario and seed give identical tables, on one process or several."""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import swarmsim.vehicles.simulate as simulate_module
from swarmsim.scenario.loader import load_scenario
from swarmsim.vehicles import simulate_vehicles

PHYSICAL = {
    "mode": "physical",
    "fleet": 9,
    "capacity": 45,
    "breakdowns": {"mtbf": 60, "mttr": 8},
    "transit": {"model": "trip", "min": 3, "max": 6},
}


@pytest.fixture(scope="module", params=["aggregate", "physical"])
def scenario(request):
    sc = load_scenario("paper/case-3-2")
    if request.param == "physical":
        sc = dataclasses.replace(sc, vehicles=PHYSICAL)
    return sc


def run(sc, seed, **kw):
    return simulate_vehicles(sc, replicates=3, seed=seed, steps=120, detail=(0, 2), **kw)


def test_same_seed_same_tables(scenario):
    a, b = run(scenario, 11).tables(), run(scenario, 11).tables()
    assert set(a) == {"trajectories", "trips", "positions", "segments", "routes", "events"}
    for name in a:
        pd.testing.assert_frame_equal(a[name], b[name], check_exact=True)
    assert len(a["trips"]) > 0 and len(a["positions"]) > 0 and len(a["segments"]) > 0


def test_other_seed_other_tables(scenario):
    a, b = run(scenario, 11), run(scenario, 12)
    assert not np.array_equal(a.levels, b.levels)
    assert not a.trips().equals(b.trips())


def test_workers_do_not_change_results(scenario):
    one = run(scenario, 13)
    two = run(scenario, 13, workers=2)
    np.testing.assert_array_equal(one.levels, two.levels)
    for name in ("trips", "routes", "positions", "segments", "events"):
        pd.testing.assert_frame_equal(one.tables()[name], two.tables()[name], check_exact=True)


class _Marked:
    """A chunk task that returns ``(pid, runs)``; the first range a pool worker starts
    leaves a mark that this process waits for before its first replicate, so that both
    compute part of the run (else a short run is done here before the pool has started)."""

    def __init__(self, task, marker: Path, parent: int):
        self.task, self.marker, self.parent = task, marker, parent

    def __call__(self, a: int, n: int):
        if os.getpid() != self.parent:
            self.marker.touch()
        deadline = time.monotonic() + 300
        while not self.marker.exists():
            assert time.monotonic() < deadline, "no pool worker started within 300 s"
            time.sleep(0.01)
        return os.getpid(), self.task(a, n)


def test_this_process_and_the_pool_share_a_run_bit_for_bit(scenario, tmp_path, monkeypatch):
    real = simulate_module.share_range
    where: dict[int, int] = {}

    def marked(task, first, count, workers, on_done, preload=None):
        # the default preload (None), not the vehicle level's: the wrapped task's module is
        # this test file, which the forkserver is to import
        def done(a, n, result):
            pid, runs = result
            where.update((r, pid) for r in range(a, a + n))
            on_done(a, n, runs)

        real(_Marked(task, tmp_path / "started", os.getpid()), first, count, workers, done)

    kw = dict(replicates=20, seed=15, steps=120, detail=(2, 21), first_replicate=2)
    one = simulate_vehicles(scenario, **kw)
    monkeypatch.setattr(simulate_module, "share_range", marked)
    seen: list[tuple[int, int]] = []

    def progress(k: int) -> None:  # called on this thread, as the run goes
        seen.append((k, threading.get_ident()))

    two = simulate_vehicles(scenario, workers=2, progress=progress, **kw)
    assert sum(k for k, _ in seen) == 20 * 120
    assert {ident for _, ident in seen} == {threading.get_ident()}
    assert sorted(where) == list(range(2, 22))
    here = {r for r, pid in where.items() if pid == os.getpid()}
    assert here and len(here) < 20  # both took part; this process from the end
    assert here == set(range(22 - len(here), 22))
    np.testing.assert_array_equal(two.replicate_index, np.arange(2, 22))
    for name in ("levels", "in_transit", "external"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))
    a, b = one.tables(), two.tables()
    for name in a:
        pd.testing.assert_frame_equal(a[name], b[name], check_exact=True)


def test_replicate_does_not_depend_on_the_number_of_replicates(scenario):
    many = simulate_vehicles(scenario, replicates=3, seed=14, steps=60)
    few = simulate_vehicles(scenario, replicates=1, seed=14, steps=60)
    np.testing.assert_array_equal(many.levels[0], few.levels[0])


def test_progress_counts_replicate_steps(scenario):
    seen = []
    simulate_vehicles(scenario, replicates=3, seed=1, steps=40, progress=seen.append)
    assert sum(seen) == 3 * 40


def test_same_seed_same_parquet_files(scenario, tmp_path):
    from swarmsim.io import write_parquet

    for k in (1, 2):
        for name, frame in run(scenario, 21).tables().items():
            write_parquet(frame, tmp_path / f"{k}" / f"{name}.parquet")
    for name in ("trajectories", "trips"):
        assert (tmp_path / "1" / f"{name}.parquet").read_bytes() == (
            tmp_path / "2" / f"{name}.parquet"
        ).read_bytes()
