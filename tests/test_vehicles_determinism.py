"""The same scenario and seed give identical tables, on one process or several."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest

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
